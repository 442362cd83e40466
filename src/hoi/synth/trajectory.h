// Timing of synthetic motion: the minimum-jerk profile that human reaches and transports follow
// (hoi-facts.md), and rigid-pose paths sampled from it at the dataset's frame rate.
#pragma once
#include <torch/types.h>

#include <cstdint>

namespace hoi::synth {

// Minimum-jerk progress s(τ) = 10τ³ − 15τ⁴ + 6τ⁵ for τ in [0, 1] (clamped outside); s(0) = 0,
// s(1) = 1, zero velocity and acceleration at both ends.
double min_jerk(double tau);
// ds/dτ = 30τ² − 60τ³ + 30τ⁴; 1.875 at τ = ½ (peak speed 1.875·A/D for amplitude A, duration D).
double min_jerk_velocity(double tau);

// Frames a movement of `duration_s` seconds spans at `fps`, at least 2 (both end poses).
int64_t frames_for(double duration_s, double fps);
// Duration (s) of a movement of `distance_m` whose minimum-jerk peak speed is `peak_speed_mps`,
// kept within [min_s, max_s]: D = 1.875·A / v_peak.
double duration_for(double distance_m, double peak_speed_mps, double min_s, double max_s);

// n >= 2 frames of minimum-jerk progress from 0 to 1, first and last included: [n] float64.
torch::Tensor min_jerk_progress(int64_t n);

// A rigid path between two poses sampled at minimum-jerk progress: rotations by slerp, positions
// linearly in the progress. R0/R1 [3,3], t0/t1 [3], progress [n] -> rotations [n,3,3], positions [n,3].
struct RigidPath {
  torch::Tensor rotations;  // [n, 3, 3]
  torch::Tensor positions;  // [n, 3]
};
RigidPath rigid_path(const torch::Tensor& R0, const torch::Tensor& t0, const torch::Tensor& R1,
                     const torch::Tensor& t1, const torch::Tensor& progress);

}  // namespace hoi::synth

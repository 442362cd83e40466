// Timing of synthetic motion: the minimum-jerk profile that human reaches and transports follow
// (hoi-facts.md), and the rigid pose part of the way between two poses.
#pragma once
#include <cstdint>

#include "hoi/geometry/rigid.h"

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

// The pose a fraction s of the way from a (s = 0) to b (s = 1): the rotation by slerp, the
// position linearly. Reaches, transports and every other rigid path of the builder.
geometry::Posed rigid_between(const geometry::Posed& a, const geometry::Posed& b, double s);

}  // namespace hoi::synth

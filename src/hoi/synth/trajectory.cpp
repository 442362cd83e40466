// Minimum-jerk timing and rigid pose paths.
#include "hoi/synth/trajectory.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>

#include "hoi/core/error.h"
#include "hoi/geometry/rotation.h"

namespace hoi::synth {

double min_jerk(double tau) {
  const double t = std::clamp(tau, 0.0, 1.0);
  return t * t * t * (10.0 + t * (-15.0 + 6.0 * t));
}

double min_jerk_velocity(double tau) {
  if (tau <= 0.0 || tau >= 1.0) return 0.0;
  const double t2 = tau * tau;
  return 30.0 * t2 * (1.0 - 2.0 * tau + t2);
}

int64_t frames_for(double duration_s, double fps) {
  if (!(duration_s >= 0) || !(fps > 0)) throw Error("frames_for: duration must be >= 0 and fps > 0");
  return std::max<int64_t>(2, static_cast<int64_t>(std::llround(duration_s * fps)) + 1);
}

double duration_for(double distance_m, double peak_speed_mps, double min_s, double max_s) {
  if (!(peak_speed_mps > 0) || !(min_s >= 0) || max_s < min_s)
    throw Error("duration_for: need peak speed > 0 and 0 <= min_s <= max_s");
  return std::clamp(1.875 * std::abs(distance_m) / peak_speed_mps, min_s, max_s);
}

torch::Tensor min_jerk_progress(int64_t n) {
  if (n < 2) throw Error("min_jerk_progress: need at least 2 frames, got " + std::to_string(n));
  auto out = torch::empty({n}, torch::kFloat64);
  auto* p = out.data_ptr<double>();
  for (int64_t i = 0; i < n; ++i) p[i] = min_jerk(static_cast<double>(i) / static_cast<double>(n - 1));
  return out;
}

RigidPath rigid_path(const torch::Tensor& R0, const torch::Tensor& t0, const torch::Tensor& R1,
                     const torch::Tensor& t1, const torch::Tensor& progress) {
  if (R0.sizes() != c10::IntArrayRef{3, 3} || R1.sizes() != c10::IntArrayRef{3, 3} || t0.numel() != 3 ||
      t1.numel() != 3 || progress.dim() != 1)
    throw Error("rigid_path: expects R0, R1 [3,3], t0, t1 [3] and progress [n]");
  const int64_t n = progress.size(0);
  auto s = progress.to(R0.scalar_type());                                     // [n]
  RigidPath path;
  path.rotations = geometry::matrix_slerp(R0.expand({n, 3, 3}), R1.expand({n, 3, 3}), s);  // [n,3,3]
  path.positions = t0.reshape({1, 3}) + (t1 - t0).reshape({1, 3}) * s.unsqueeze(1);       // [n,3]
  return path;
}

}  // namespace hoi::synth

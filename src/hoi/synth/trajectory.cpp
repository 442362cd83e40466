// Minimum-jerk timing and rigid poses between two.
#include "hoi/synth/trajectory.h"

#include <algorithm>
#include <cmath>

#include "hoi/core/error.h"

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

geometry::Posed rigid_between(const geometry::Posed& a, const geometry::Posed& b, double s) {
  return {geometry::slerp(a.R, b.R, s), a.t + (b.t - a.t) * s};
}

}  // namespace hoi::synth

#include "hoi/importers/world_frame.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/objects/object.h"

namespace hoi::importers {

namespace {
const char* const kAxes[6] = {"x", "-x", "y", "-y", "z", "-z"};
torch::Tensor axis_vector(int i) {
  auto v = torch::zeros({3});
  v[i / 2] = i % 2 ? -1.f : 1.f;
  return v;
}
}  // namespace

torch::Tensor up_rotation(const std::string& axis, const std::string& option) {
  // Rows of the rotation: each maps the named axis onto +z and keeps a right-handed frame.
  if (axis == "z") return torch::eye(3);
  if (axis == "-z") return torch::tensor({1.f, 0.f, 0.f, 0.f, -1.f, 0.f, 0.f, 0.f, -1.f}).view({3, 3});
  if (axis == "y") return torch::tensor({1.f, 0.f, 0.f, 0.f, 0.f, -1.f, 0.f, 1.f, 0.f}).view({3, 3});
  if (axis == "-y") return torch::tensor({1.f, 0.f, 0.f, 0.f, 0.f, 1.f, 0.f, -1.f, 0.f}).view({3, 3});
  if (axis == "x") return torch::tensor({0.f, 0.f, -1.f, 0.f, 1.f, 0.f, 1.f, 0.f, 0.f}).view({3, 3});
  if (axis == "-x") return torch::tensor({0.f, 0.f, 1.f, 0.f, 1.f, 0.f, -1.f, 0.f, 0.f}).view({3, 3});
  throw Error(option + " '" + axis + "' is not an axis; use x, y, z, -x, -y or -z");
}

std::string nearest_axis_name(const torch::Tensor& v) {
  int best = 4;
  float best_dot = -2;
  for (int i = 0; i < 6; ++i) {
    const float d = axis_vector(i).dot(v.to(torch::kFloat)).item<float>();
    if (d > best_dot) best_dot = d, best = i;
  }
  return kAxes[best];
}

UpEstimate estimate_up_axis(const std::vector<torch::Tensor>& positions) {
  double score[6] = {0, 0, 0, 0, 0, 0};
  double rise[6] = {0, 0, 0, 0, 0, 0};
  for (const auto& p : positions) {
    if (p.size(0) < 2) continue;
    auto d = (p - p[0]).to(torch::kFloat);
    for (int i = 0; i < 6; ++i) {
      auto s = d.matmul(axis_vector(i));
      const double hi = at::quantile(s, 0.95).item<double>(), lo = at::quantile(s, 0.05).item<double>();
      score[i] += hi - 4.0 * std::max(0.0, -lo);
      rise[i] = std::max(rise[i], hi);
    }
  }
  int best = 0;
  for (int i = 1; i < 6; ++i)
    if (score[i] > score[best]) best = i;
  check(rise[best] > 0.02,
        "the up axis of the capture cannot be estimated: no object rises 2 cm off where it starts; pass --up "
        "(x, y, z, -x, -y or -z)");
  std::ostringstream s;
  s.precision(3);
  for (int i = 0; i < 6; ++i) s << (i ? ", " : "") << kAxes[i] << " " << score[i];
  return {kAxes[best], s.str()};
}

std::string choose_up_axis(const std::string& up, const std::vector<torch::Tensor>& positions,
                           const std::string& command, std::ostream& log) {
  if (up != "auto") return up;
  const auto est = estimate_up_axis(positions);
  log << command << ": up axis " << est.axis << " (estimated from how the objects are lifted; scores " << est.scores
      << "); pass --up to override\n";
  return est.axis;
}

std::string upward_axis(const torch::Tensor& R) {
  return nearest_axis_name(R.to(torch::kFloat).transpose(0, 1).matmul(torch::tensor({0.f, 0.f, 1.f})));
}

double lowest_point(const objects::Object& object, const torch::Tensor& angle, const torch::Tensor& R,
                    const torch::Tensor& t) {
  auto pts = object.posed_points(angle.to(torch::kFloat), R.to(torch::kFloat), t.to(torch::kFloat)).points;
  auto low = std::get<0>(pts.select(2, 2).min(1));  // [T]
  const int64_t f = low.argmin().item<int64_t>();
  geometry::Mat3f Rf;
  auto Ra = R[f].to(torch::kFloat).contiguous();
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) Rf.m[i][j] = Ra[i][j].item<float>();
  const geometry::Vec3f tf{t[f][0].item<float>(), t[f][1].item<float>(), t[f][2].item<float>()};
  double z = low[f].item<double>();
  for (const auto& mesh : object.posed_meshes(angle[f].item<float>(), Rf, tf))
    for (const auto& v : mesh.vertices) z = std::min(z, static_cast<double>(v.z));
  return z;
}

}  // namespace hoi::importers

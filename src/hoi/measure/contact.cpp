// Posing HOI sequences and measuring penetration, distance, contact and interpenetration volume.
#include "hoi/measure/contact.h"

#include <torch/torch.h>

#include <vector>

#include "hoi/core/error.h"
#include "hoi/geometry/sdf.h"

namespace hoi::measure {

PosedSequence pose_sequence(const data::HoiSequence& seq, const hand::HandModel& left, const hand::HandModel& right) {
  if (left.side() != hand::Side::kLeft || right.side() != hand::Side::kRight)
    throw Error("pose_sequence: pass the left hand model first, then the right one");
  torch::NoGradGuard no_grad;
  const int64_t T = seq.n_frames();
  torch::Tensor origin = seq.origin.defined() ? seq.origin.to(torch::kFloat32) : torch::zeros({3});
  PosedSequence p;
  const hand::HandModel* models[2] = {&left, &right};
  for (int s = 0; s < 2; ++s) {
    const Side side = static_cast<Side>(s);
    auto rot = seq.hand_rotations(side);               // [T,16,3,3]
    auto trans = seq.hand_translation(side) + origin;  // [T,3]
    std::vector<torch::Tensor> verts, kps;
    constexpr int64_t kChunk = 256;
    for (int64_t a = 0; a < T; a += kChunk) {
      const int64_t n = std::min(kChunk, T - a);
      auto out = models[s]->forward(rot.narrow(0, a, n), trans.narrow(0, a, n));
      verts.push_back(out.vertices);
      kps.push_back(out.keypoints);
    }
    p.vertices[s] = torch::cat(verts, 0);  // [T,V,3]
    p.keypoints[s] = torch::cat(kps, 0);   // [T,21,3]
  }
  p.angle = seq.object_articulation().clone();        // [T]
  p.rotation = seq.object_rotation();                 // [T,3,3]
  p.translation = seq.object_translation() + origin;  // [T,3]
  return p;
}

SideMeasures measure_vertices(const torch::Tensor& vertices, const torch::Tensor& angle, const torch::Tensor& rotation,
                              const torch::Tensor& translation, const objects::Object& object,
                              const ContactOptions& options) {
  torch::NoGradGuard no_grad;
  const int64_t T = vertices.size(0);
  if (vertices.dim() != 3 || vertices.size(2) != 3 || angle.sizes() != c10::IntArrayRef{T} ||
      rotation.sizes() != c10::IntArrayRef{T, 3, 3} || translation.sizes() != c10::IntArrayRef{T, 3})
    throw Error("measure_vertices: expects vertices [T,V,3], angle [T], rotation [T,3,3], translation [T,3]");
  // Only vertices near the object's bounding sphere need its signed distance: for the others
  // |v - c| - r is a lower bound of it larger than every threshold here (see contact.h).
  constexpr float kExactWithin = 0.02f;
  auto pts = object.posed_points(angle, rotation, translation).points;  // [T,P,3]
  auto centre = pts.mean(1, /*keepdim=*/true);                          // [T,1,3]
  auto radius = (pts - centre).norm(2, -1).amax(1, /*keepdim=*/true);   // [T,1]
  auto sdf = (vertices - centre).norm(2, -1) - radius;                  // [T,V] lower bound
  auto near = (sdf < kExactWithin).nonzero();                           // [M,2]
  if (near.size(0) > 0) {
    auto f = near.select(1, 0), v = near.select(1, 1);
    auto p = vertices.index({f, v}).unsqueeze(1);  // [M,1,3]
    auto exact = object.sdf(p, angle.index({f}), rotation.index({f}), translation.index({f}));
    sdf.index_put_({f, v}, exact.squeeze(1));
  }
  SideMeasures m;
  m.distance_m = std::get<0>(sdf.min(1));                              // [T]
  m.penetration_m = (-m.distance_m).clamp_min(0);                      // [T]
  auto close = (sdf.abs() < options.contact_threshold_m) | (sdf < 0);  // [T,V]
  m.contact = close.sum(1) >= options.min_contact_vertices;            // [T]
  return m;
}

FrameMeasures measure_frames(const PosedSequence& posed, const objects::Object& object, const ContactOptions& options) {
  FrameMeasures m;
  for (int s = 0; s < 2; ++s) {
    auto side = measure_vertices(posed.vertices[s], posed.angle, posed.rotation, posed.translation, object, options);
    m.penetration_m[s] = side.penetration_m;
    m.distance_m[s] = side.distance_m;
    m.contact[s] = side.contact;
  }
  return m;
}

double interpenetration_volume(const PosedSequence& posed, const hand::HandModel& hand_model, hand::Side side,
                               int64_t t, const objects::Object& object, float pitch) {
  torch::NoGradGuard no_grad;
  const int s = static_cast<int>(side);
  if (t < 0 || t >= posed.vertices[s].size(0))
    throw Error("interpenetration_volume: frame " + std::to_string(t) + " outside the sequence");
  if (!(pitch > 0)) throw Error("interpenetration_volume: pitch must be positive");
  auto verts = posed.vertices[s][t].contiguous();  // [V,3]
  auto lo = std::get<0>(verts.min(0)), hi = std::get<0>(verts.max(0));
  // Voxel centres over the hand's box; only those inside the object are tested against the hand.
  std::vector<torch::Tensor> axes;
  for (int k = 0; k < 3; ++k)
    axes.push_back(torch::arange(lo[k].item<float>() + pitch / 2, hi[k].item<float>(), pitch));
  auto grid = torch::meshgrid({axes[0], axes[1], axes[2]}, "ij");
  auto centres = torch::stack({grid[0].reshape(-1), grid[1].reshape(-1), grid[2].reshape(-1)}, 1);  // [N,3]
  if (centres.size(0) == 0) return 0.0;
  auto sdf = object.sdf(centres.unsqueeze(0), posed.angle.narrow(0, t, 1), posed.rotation.narrow(0, t, 1),
                        posed.translation.narrow(0, t, 1))[0];  // [N]
  auto inside_obj = centres.index({sdf < 0}).contiguous();      // [M,3]
  if (inside_obj.size(0) == 0) return 0.0;
  geometry::TriMesh mesh = hand_model.mesh(verts);  // closed (tests/test_data.cpp), so inside is defined
  std::vector<geometry::Vec3f> pts(inside_obj.size(0));
  const float* p = inside_obj.data_ptr<float>();
  for (size_t i = 0; i < pts.size(); ++i) pts[i] = {p[3 * i], p[3 * i + 1], p[3 * i + 2]};
  auto w = geometry::winding_numbers(mesh, pts);
  int64_t n = 0;
  for (float x : w) n += x >= 0.5f;
  return static_cast<double>(n) * pitch * pitch * pitch;
}

}  // namespace hoi::measure

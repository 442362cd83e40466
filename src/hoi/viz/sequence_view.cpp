// HoiSequence -> render::MeshSequence: skinned hand vertices and posed object parts per frame.
#include "hoi/viz/sequence_view.h"

#include <torch/torch.h>

#include "hoi/core/error.h"

namespace hoi::viz {
namespace {

render::HandTrack hand_track(const torch::Tensor& vertices, const hand::HandModel& model) {  // [T, V, 3]
  render::HandTrack track;
  const bool left = model.side() == hand::Side::kLeft;
  track.name = hand::side_name(model.side()) + "_hand";
  track.color = left ? render::colors::left_hand : render::colors::right_hand;
  auto faces = model.faces().to(torch::kInt32).contiguous();  // [F, 3]
  const int32_t* f = faces.data_ptr<int32_t>();
  for (int64_t i = 0; i < faces.size(0); ++i) track.faces.push_back({f[3 * i], f[3 * i + 1], f[3 * i + 2]});
  auto v = vertices.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  const int64_t T = v.size(0), V = v.size(1);
  const float* p = v.data_ptr<float>();
  track.frames.resize(T);
  for (int64_t t = 0; t < T; ++t) {
    track.frames[t].resize(V);
    for (int64_t k = 0; k < V; ++k, p += 3) track.frames[t][k] = {p[0], p[1], p[2]};
  }
  return track;
}

geometry::Mat3f to_mat3(const float* r) {  // row-major 3x3
  geometry::Mat3f m;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) m.m[i][j] = r[3 * i + j];
  return m;
}

}  // namespace

render::MeshSequence sequence_meshes(const measure::PosedSequence& posed, const hand::HandModel& left,
                                     const hand::HandModel& right, const objects::Object& object, float fps) {
  if (left.side() != hand::Side::kLeft || right.side() != hand::Side::kRight)
    throw Error("viz::sequence_meshes: pass the left hand model first, then the right one");
  render::MeshSequence out;
  out.fps = fps;
  out.hands.push_back(hand_track(posed.vertices[0], left));
  out.hands.push_back(hand_track(posed.vertices[1], right));
  auto R = posed.rotation.detach().to(torch::kFloat32).contiguous();     // [T, 3, 3]
  auto t = posed.translation.detach().to(torch::kFloat32).contiguous();  // [T, 3]
  auto angle = posed.angle.detach().to(torch::kFloat32).contiguous();    // [T]
  const int64_t T = R.size(0);
  for (size_t k = 0; k < object.parts().size(); ++k) {
    render::PartTrack part;
    part.name = object.parts()[k].name;
    part.mesh = object.parts()[k].mesh;
    part.color = part.name == "top" ? render::colors::object_top : render::colors::object;
    for (int64_t f = 0; f < T; ++f) {
      geometry::Mat3f rot = to_mat3(R.data_ptr<float>() + 9 * f);
      // Object::posed_meshes: the top part turned by the articulation first, then x = R x + t.
      if (k == 1) rot = rot * objects::articulation_rotation(angle.data_ptr<float>()[f]);
      const float* tf = t.data_ptr<float>() + 3 * f;
      part.poses.push_back({rot, {tf[0], tf[1], tf[2]}});
    }
    out.parts.push_back(std::move(part));
  }
  render::validate(out, "viz::sequence_meshes");
  return out;
}

render::MeshSequence sequence_meshes(const data::HoiSequence& seq, const hand::HandModel& left,
                                     const hand::HandModel& right, const objects::Object& object) {
  if (seq.object != object.name())
    throw Error("viz::sequence_meshes: the sequence is of object '" + seq.object + "' but object '" + object.name() +
                "' was given");
  return sequence_meshes(measure::pose_sequence(seq, left, right), left, right, object, static_cast<float>(seq.fps));
}

}  // namespace hoi::viz

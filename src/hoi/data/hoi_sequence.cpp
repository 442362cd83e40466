// HOI sequence views, conversions, validation, resampling and its safetensors file.
#include "hoi/data/hoi_sequence.h"

#include <ATen/ATen.h>

#include <cmath>

#include "hoi/core/error.h"
#include "hoi/geometry/rotation.h"
#include "hoi/io/safetensors.h"

namespace hoi::data {

using namespace layout;
namespace geo = hoi::geometry;

torch::Tensor HoiSequence::hand(Side s) const { return frames.narrow(1, hand_offset(s), kHandDim); }
torch::Tensor HoiSequence::hand_rot6d(Side s) const { return hand(s).narrow(1, 0, kJoints * 6).view({-1, kJoints, 6}); }
torch::Tensor HoiSequence::hand_translation(Side s) const { return hand(s).narrow(1, kHandTrans, 3); }
torch::Tensor HoiSequence::object_block() const { return frames.narrow(1, kObject, kObjectDim); }
torch::Tensor HoiSequence::object_articulation() const { return frames.select(1, kObject); }
torch::Tensor HoiSequence::object_rot6d() const { return frames.narrow(1, kObject + 1, 6); }
torch::Tensor HoiSequence::object_translation() const { return frames.narrow(1, kObject + 7, 3); }

torch::Tensor HoiSequence::hand_rotations(Side s) const { return geo::rot6d_to_matrix(hand_rot6d(s)); }
torch::Tensor HoiSequence::object_rotation() const { return geo::rot6d_to_matrix(object_rot6d()); }

namespace {
void expect_shape(const torch::Tensor& t, std::vector<int64_t> shape, const char* name) {
  if (!t.defined() || t.sizes().vec() != shape) {
    std::string want = "[", got = t.defined() ? "[" : "undefined";
    for (auto d : shape) want += std::to_string(d) + ",";
    want.back() = ']';
    if (t.defined()) {
      for (auto d : t.sizes()) got += std::to_string(d) + ",";
      got.back() = ']';
      if (t.dim() == 0) got = "[]";
    }
    throw Error("HoiSequence::from_components: " + std::string(name) + " has shape " + got + ", expected " + want);
  }
}
}  // namespace

HoiSequence HoiSequence::from_components(const torch::Tensor& left_rot, const torch::Tensor& left_trans,
                                         const torch::Tensor& right_rot, const torch::Tensor& right_trans,
                                         const torch::Tensor& obj_angle, const torch::Tensor& obj_rot,
                                         const torch::Tensor& obj_trans, const std::string& object, double fps) {
  if (!left_rot.defined() || left_rot.dim() < 1) throw Error("HoiSequence::from_components: left_rot is empty");
  const int64_t T = left_rot.size(0);
  if (T < 1) throw Error("HoiSequence::from_components: a sequence needs at least one frame");
  expect_shape(left_rot, {T, kJoints, 3, 3}, "left_rot");
  expect_shape(right_rot, {T, kJoints, 3, 3}, "right_rot");
  expect_shape(left_trans, {T, 3}, "left_trans");
  expect_shape(right_trans, {T, 3}, "right_trans");
  expect_shape(obj_angle, {T}, "obj_angle");
  expect_shape(obj_rot, {T, 3, 3}, "obj_rot");
  expect_shape(obj_trans, {T, 3}, "obj_trans");
  auto f = [](const torch::Tensor& t) { return t.detach().to(torch::kCPU, torch::kFloat32); };
  torch::Tensor origin = f(obj_trans)[0].clone();  // [3]
  auto hand_block = [&](const torch::Tensor& rot, const torch::Tensor& trans) {
    return torch::cat({geo::matrix_to_rot6d(f(rot)).reshape({T, kJoints * 6}), f(trans) - origin}, 1);  // [T,99]
  };
  HoiSequence s;
  s.frames = torch::cat({hand_block(left_rot, left_trans), hand_block(right_rot, right_trans),
                         f(obj_angle).unsqueeze(1), geo::matrix_to_rot6d(f(obj_rot)), f(obj_trans) - origin},
                        1)
                 .contiguous();  // [T,208]
  s.object = object;
  s.fps = fps;
  s.origin = origin;
  return s;
}

void HoiSequence::validate(const std::string& source) const {
  auto fail = [&](const std::string& what) { throw Error("'" + source + "': " + what); };
  if (!frames.defined() || frames.dim() != 2) fail("frames must be a 2-D tensor [T, 208]");
  if (frames.size(1) != kFrameDim)
    fail("frames have " + std::to_string(frames.size(1)) + " values per frame, expected " + std::to_string(kFrameDim) +
         " ([left 99 | right 99 | object 10])");
  if (frames.size(0) < 1) fail("the sequence has no frames");
  if (frames.scalar_type() != torch::kFloat32) fail("frames must be float32");
  if (object.empty()) fail("no object name");
  if (!(fps > 0) || !std::isfinite(fps)) fail("fps must be positive, got " + std::to_string(fps));
  auto finite = torch::isfinite(frames);
  if (!finite.all().item<bool>()) {
    auto idx = (~finite).nonzero()[0];
    fail("non-finite value (NaN or Inf) at frame " + std::to_string(idx[0].item<int64_t>()) + ", column " +
         std::to_string(idx[1].item<int64_t>()));
  }
  // Each 6D block must hold two independent columns, else Gram-Schmidt is undefined.
  auto check6d = [&](const torch::Tensor& r6, const std::string& what) {  // [..., 6]
    auto m = r6.reshape({-1, 3, 2});
    auto a = m.select(2, 0), b = m.select(2, 1);
    auto na = a.norm(2, 1), nb = b.norm(2, 1);
    auto cross = torch::cross(a, b, 1).norm(2, 1);
    auto bad = (na < 1e-4) | (nb < 1e-4) | (cross < 1e-4 * na * nb);
    if (bad.any().item<bool>()) {
      int64_t i = bad.nonzero()[0][0].item<int64_t>();
      fail(what + " has a degenerate 6D rotation (zero or parallel columns) at row " + std::to_string(i));
    }
  };
  check6d(hand_rot6d(Side::kLeft), "left hand");
  check6d(hand_rot6d(Side::kRight), "right hand");
  check6d(object_rot6d(), "object");
}

HoiSequence HoiSequence::resampled(double target_fps) const {
  if (!(target_fps > 0)) throw Error("resampled: target fps must be positive");
  const int64_t T = n_frames();
  const double duration = (T - 1) / fps;
  const int64_t T2 = std::max<int64_t>(1, static_cast<int64_t>(std::floor(duration * target_fps + 1e-6)) + 1);
  auto src_t = torch::arange(T2, torch::kFloat64) * (fps / target_fps);  // [T2] positions in source frames
  auto i0 = src_t.floor().clamp(0, T - 1).to(torch::kInt64);
  auto i1 = (i0 + 1).clamp_max(T - 1);
  auto w = (src_t - i0.to(torch::kFloat64)).clamp(0, 1).to(torch::kFloat32);  // [T2]
  auto f0 = frames.index_select(0, i0), f1 = frames.index_select(0, i1);      // [T2,208]
  auto out = f0 + (f1 - f0) * w.unsqueeze(1);          // linear for translations and articulation
  auto slerp6d = [&](int64_t offset, int64_t count) {  // count rotations of 6 floats at offset
    auto r0 = geo::rot6d_to_matrix(f0.narrow(1, offset, count * 6).reshape({T2, count, 6}));
    auto r1 = geo::rot6d_to_matrix(f1.narrow(1, offset, count * 6).reshape({T2, count, 6}));
    auto r = geo::matrix_slerp(r0, r1, w.view({T2, 1}).expand({T2, count}));
    out.narrow(1, offset, count * 6).copy_(geo::matrix_to_rot6d(r).reshape({T2, count * 6}));
  };
  slerp6d(kLeft, kJoints);
  slerp6d(kRight, kJoints);
  slerp6d(kObject + 1, 1);
  HoiSequence s = *this;
  s.frames = out.contiguous();
  s.fps = target_fps;
  return s;
}

void save_sequence(const std::string& path, const HoiSequence& seq, const std::string& id) {
  seq.validate(path);
  torch::Tensor origin = seq.origin.defined() ? seq.origin : torch::zeros({3});
  io::save_safetensors(
      path, {{"frames", seq.frames}, {"origin", origin.to(torch::kFloat32)}},
      {{"id", id}, {"object", seq.object}, {"fps", std::to_string(seq.fps)}, {"layout", "hoigpt-frame-208"}});
}

HoiSequence load_sequence(const std::string& path) {
  auto file = io::load_safetensors(path);
  HoiSequence s;
  s.frames = file.at("frames", path);
  s.origin = file.has("origin") ? file.at("origin") : torch::zeros({3});
  if (s.origin.numel() != 3) throw Error("'" + path + "': origin must have 3 values");
  auto meta = [&](const char* key) {
    auto it = file.metadata.find(key);
    if (it == file.metadata.end())
      throw Error("'" + path + "': metadata has no '" + key + "' (write sequences with hoi::data::save_sequence)");
    return it->second;
  };
  if (meta("layout") != "hoigpt-frame-208")
    throw Error("'" + path + "': layout '" + meta("layout") + "' is not hoigpt-frame-208");
  s.object = meta("object");
  try {
    s.fps = std::stod(meta("fps"));
  } catch (const std::exception&) {
    throw Error("'" + path + "': metadata fps '" + meta("fps") + "' is not a number");
  }
  s.validate(path);
  return s;
}

}  // namespace hoi::data

#include "hoi/tokenizer/refine.h"

#include <torch/torch.h>
#include <cmath>

#include "hoi/core/error.h"
#include "hoi/data/frame_pose.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/geometry/rotation.h"
#include "hoi/objects/object.h"

namespace hoi::tokenizer {

using data::split_frames;
using hand::HandSubset;

namespace L = data::layout;

namespace {
constexpr double kCm = 100.0;
constexpr double kPi = 3.14159265358979323846;

struct ObjectPose {
  torch::Tensor angle, rot, trans;
  ObjectPose select(const torch::Tensor& idx) const {
    return {angle.index_select(0, idx), rot.index_select(0, idx), trans.index_select(0, idx)};
  }
};

// One hand's block [N, 99] posed: vertices [N, K, 3] and the inscribed sphere centres [N, S, 3].
struct PosedHand {
  torch::Tensor vertices, centres;
};
PosedHand pose_hand(const HandSubset& hand, const torch::Tensor& block) {
  auto rot = geometry::rot6d_to_matrix(block.narrow(1, 0, L::kHandTrans).reshape({-1, L::kJoints, 6}));
  auto p = hand::pose_subset(hand, rot, block.narrow(1, L::kHandTrans, 3));
  return {p.vertices, hand::sphere_centres(hand, p.keypoints)};
}
torch::Tensor signed_distance(const objects::Object& object, const ObjectPose& p, const torch::Tensor& points) {
  return object.sdf(points, p.angle, p.rot, p.trans);
}
// How deep each inscribed sphere is cut, r_i - D(c_i) clamped at 0, in cm, from the centres' signed
// distances (metres) and the radii in cm.
torch::Tensor sphere_overlap_cm(const torch::Tensor& centre_distance, const torch::Tensor& radius_cm) {
  return (radius_cm - centre_distance * kCm).clamp_min(0);
}
// The penetration energy of a depth x >= 0 in cm: x^2 + linear x.
torch::Tensor depth_energy(const torch::Tensor& x, double linear) { return x.pow(2) + linear * x; }

// The escape search of RefineOptions::escape_cm: for each hand-frame of `posed` (at poses `p`)
// cut deeper than escape_from_mm, the rigid shift (metres) of the least penetration energy over
// 26 directions x 1..escape_cm cm, kept when it at least halves the frame's energy; zero
// elsewhere. [N, 3].
torch::Tensor escape_shifts(const objects::Object& object, const ObjectPose& p, const PosedHand& posed,
                            const torch::Tensor& radius_cm, bool use_spheres, const RefineOptions& o) {
  const int64_t N = posed.vertices.size(0);
  auto shifts = torch::zeros({N, 3});
  if (o.escape_cm <= 0) return shifts;
  // Every fourth vertex is enough to rank shifts; their depth counts four times.
  auto verts = posed.vertices.slice(1, 0, posed.vertices.size(1), 4).contiguous();
  auto centres = use_spheres ? posed.centres.contiguous() : torch::zeros({N, 0, 3});
  auto distance = [&](const torch::Tensor& points, const ObjectPose& q) {
    return object.sdf_values(points, q.angle, q.rot, q.trans);
  };
  auto centre_distance = [&](const torch::Tensor& points, const ObjectPose& q) {  // undefined without spheres
    return use_spheres ? distance(points, q) : torch::Tensor();
  };
  // Energy [B] from the vertices' and centres' signed distances [B, ...] (metres).
  auto energy_of = [&](const torch::Tensor& dv, const torch::Tensor& dc) {
    auto e = 4.0 * depth_energy((-dv * kCm).clamp_min(0), o.linear).sum(1);
    if (use_spheres) e = e + o.spheres * depth_energy(sphere_overlap_cm(dc, radius_cm), o.linear).sum(1);
    return e;
  };
  const auto dv0 = distance(verts, p), dc0 = centre_distance(centres, p);
  auto e0 = energy_of(dv0, dc0);  // [N]
  auto deepest = (-dv0).amax(1);
  if (use_spheres) deepest = torch::max(deepest, sphere_overlap_cm(dc0, radius_cm).amax(1) / kCm);
  auto cut_idx = (deepest > o.escape_from_mm / 1000.0).nonzero().view({-1});
  if (cut_idx.size(0) == 0) return shifts;
  // Candidate shifts: the 26 grid directions, normalised, at 1, 2, ... escape_cm cm.
  std::vector<float> cand;
  for (int x = -1; x <= 1; ++x)
    for (int y = -1; y <= 1; ++y)
      for (int z = -1; z <= 1; ++z) {
        if (x == 0 && y == 0 && z == 0) continue;
        const float n = std::sqrt(static_cast<float>(x * x + y * y + z * z));
        for (int k = 1; k <= static_cast<int>(o.escape_cm); ++k)
          for (int d : {x, y, z}) cand.push_back(static_cast<float>(d) / n * static_cast<float>(k) / kCm);
      }
  const auto C = static_cast<int64_t>(cand.size() / 3);
  auto delta = torch::tensor(cand).view({C, 1, 3});
  for (int64_t i = 0; i < cut_idx.size(0); ++i) {
    const int64_t f = cut_idx[i].item<int64_t>();
    ObjectPose q = p.select(torch::full({C}, f, torch::kLong));
    auto e = energy_of(distance((verts[f].unsqueeze(0) + delta).contiguous(), q),
                       centre_distance((centres[f].unsqueeze(0) + delta).contiguous(), q)) +
             o.stay * (delta.view({C, 3}) * kCm).pow(2).sum(1);
    const int64_t best = e.argmin().item<int64_t>();
    if (e[best].item<double>() <= 0.5 * e0[f].item<double>()) shifts[f] = delta[best][0];
  }
  return shifts;
}
}  // namespace

torch::Tensor refine_penetration(const torch::Tensor& frames, const objects::Object& object, const HandSubset hands[2],
                                 const RefineOptions& o, RefineReport* report) {
  check(frames.dim() == 2 && frames.size(1) == L::kFrameDim && frames.size(0) > 0,
        "refine_penetration: expects frames [T > 0, 208], got " + c10::str(frames.sizes()));
  check(o.steps >= 0 && o.lr > 0 && o.stay >= 0 && o.spheres >= 0 && o.contact >= 0 && o.escape_cm >= 0 &&
            o.smooth >= 0 && o.rotation_scale >= 0 && o.keep >= 0 && o.linear >= 0 && o.translation_scale > 0 &&
            o.near_m > 0 && o.pad >= 0,
        "refine_penetration: steps, stay, spheres, contact, escape_cm, smooth, keep, linear, pad and rotation_scale "
        "must be >= 0, lr, "
        "translation_scale and near_m > 0");
  check(torch::isfinite(frames).all().item<bool>(), "refine_penetration: the frames hold NaN or infinite values");
  torch::NoGradGuard no_grad;
  const int64_t T = frames.size(0);
  auto out = frames.to(torch::kFloat32).contiguous().clone();
  const auto fp = split_frames(out);
  const ObjectPose pose{fp.angle, fp.rot, fp.trans};
  // Adam moves each variable by about lr per step: the translation variables are translation_scale
  // cm each, the rotation ones rotation_scale 6D units. `phys` turns variables into the units the
  // stay and smooth terms weigh (cm; the rotation variables themselves).
  auto scale = torch::cat({torch::full({L::kHandTrans}, o.rotation_scale), torch::full({3}, o.translation_scale / kCm)})
                   .to(torch::kFloat32);
  auto phys = torch::cat({torch::ones({L::kHandTrans}), torch::full({3}, o.translation_scale)}).to(torch::kFloat32);
  RefineReport rep;
  double after_mm[2] = {0, 0}, sphere_after_mm[2] = {0, 0};
  for (int s = 0; s < 2; ++s) {
    auto block = out.narrow(1, s == 0 ? L::kLeft : L::kRight, L::kHandDim);  // a view: written in place below
    const auto radius = hands[s].sphere_radius.view({1, -1}) * kCm;          // [1, S] cm
    const bool use_spheres = o.spheres > 0 && radius.size(1) > 0;
    const auto posed = pose_hand(hands[s], block);
    auto d0 = signed_distance(object, pose, posed.vertices);  // [T, K]
    const double before = (-d0).clamp_min(0).max().item<double>();
    double sphere_before_mm = 0;
    if (use_spheres)
      sphere_before_mm =
          sphere_overlap_cm(signed_distance(object, pose, posed.centres), radius).max().item<double>() * 10.0;
    rep.depth_before_mm = std::max(rep.depth_before_mm, before * 1000.0);
    rep.sphere_before_mm = std::max(rep.sphere_before_mm, sphere_before_mm);
    after_mm[s] = before * 1000.0;
    sphere_after_mm[s] = sphere_before_mm;
    if (o.steps == 0 || (before <= 0 && sphere_before_mm <= 0)) continue;  // nothing in: as decoded
    // The hand-frames within near_m of the surface, widened by `pad` frames each way.
    auto near = (d0.amin(1) < o.near_m).to(torch::kFloat32).view({1, 1, T});
    if (o.pad > 0) near = torch::max_pool1d(near, 2 * o.pad + 1, 1, o.pad);
    auto idx = near.view({T}).nonzero().view({-1});
    const int64_t N = idx.size(0);
    auto sel = block.index_select(0, idx);
    auto sp = pose.select(idx);
    auto touching = (d0.index_select(0, idx) < o.tau_m).to(torch::kFloat32);  // [N, K]: kept on the surface
    auto in_contact = touching.amax(1);                                       // [N]: the frame stays in contact
    auto consecutive = N > 1 ? (idx.narrow(0, 1, N - 1) - idx.narrow(0, 0, N - 1) == 1).to(torch::kFloat32).unsqueeze(1)
                             : torch::Tensor();
    torch::AutoGradMode grad_on(true);
    // offset [N, 99]: 96 rotation values (times rotation_scale), then the translation in cm,
    // starting from the escape shifts.
    auto offset = torch::zeros({N, L::kHandDim});
    const PosedHand start{posed.vertices.index_select(0, idx), posed.centres.index_select(0, idx)};
    offset.narrow(1, L::kHandTrans, 3)
        .copy_(escape_shifts(object, sp, start, radius, use_spheres, o) / (o.translation_scale / kCm));
    offset.requires_grad_(true);
    torch::optim::Adam opt({offset}, torch::optim::AdamOptions(o.lr));
    for (int step = 0; step < o.steps; ++step) {
      // Cosine decay to a tenth of lr, so the last steps settle rather than oscillate.
      const double c = 0.5 * (1 + std::cos(kPi * step / std::max(1, o.steps - 1)));
      static_cast<torch::optim::AdamOptions&>(opt.param_groups()[0].options()).lr(o.lr * (0.1 + 0.9 * c));
      opt.zero_grad();
      const auto moved = pose_hand(hands[s], sel + offset * scale);
      auto d = signed_distance(object, sp, moved.vertices) * kCm;  // [N, K] cm
      auto depth = (-d).clamp_min(0);
      auto per_frame =
          (depth_energy(depth, o.linear) + o.keep * touching * (d - o.tau_m * kCm).clamp_min(0).pow(2)).sum(1) +
          o.contact * in_contact * (d.amin(1) - 0.5 * o.tau_m * kCm).clamp_min(0).pow(2);
      if (use_spheres)
        per_frame =
            per_frame +
            o.spheres *
                depth_energy(sphere_overlap_cm(signed_distance(object, sp, moved.centres), radius), o.linear).sum(1);
      auto energy = per_frame.mean() + o.stay * (offset * phys).pow(2).sum(1).mean();
      if (consecutive.defined())
        energy =
            energy +
            o.smooth *
                (consecutive * ((offset.narrow(0, 1, N - 1) - offset.narrow(0, 0, N - 1)) * phys).pow(2)).sum(1).mean();
      energy.backward();
      opt.step();
    }
    torch::NoGradGuard ng;
    block.index_copy_(0, idx, sel + offset * scale);
    rep.steps = o.steps;
    const auto refined = pose_hand(hands[s], block);
    after_mm[s] = (-signed_distance(object, pose, refined.vertices)).clamp_min(0).max().item<double>() * 1000.0;
    if (use_spheres)
      sphere_after_mm[s] =
          sphere_overlap_cm(signed_distance(object, pose, refined.centres), radius).max().item<double>() * 10.0;
    rep.max_shift_mm = std::max(rep.max_shift_mm, offset.narrow(1, L::kHandTrans, 3).norm(2, 1).max().item<double>() *
                                                      o.translation_scale * 10.0);
  }
  rep.depth_after_mm = std::max(after_mm[0], after_mm[1]);
  rep.sphere_after_mm = std::max(sphere_after_mm[0], sphere_after_mm[1]);
  if (report) *report = rep;
  return out;
}

}  // namespace hoi::tokenizer

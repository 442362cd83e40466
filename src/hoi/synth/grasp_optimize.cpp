// The grasp optimiser: candidates start with the palm facing the surface, then Adam minimises
// contact + penetration + force-closure + joint-limit + self-collision energies through the hand's
// skinning and the object's signed distance; the survivors are re-measured on the full mesh.
#include "hoi/synth/grasp_optimize.h"

#include <torch/optim/adam.h>

#include <array>
#include <cmath>

#include "hoi/core/error.h"
#include "hoi/geometry/rotation.h"
#include "hoi/hand/poses.h"

namespace hoi::synth::detail {
namespace {

namespace F = torch::indexing;
constexpr int kRegionVertices = 6;  // vertices per contact region

// Energy weights (metres and radians in, DexGraspNet's proportions; see docs/grasps.md).
constexpr double kWContact = 300, kWPenetration = 1000, kWTable = 1000, kWClosure = 2,
                 kWJoints = 10, kWSelf = 100, kWWrist = 100, kWCoupling = 1, kWHands = 100;
constexpr double kPenetrationMargin = 0.0005;  // vertices are pushed this far out of the object
constexpr double kTableMargin = 0.003;          // and this far above the support plane
constexpr double kSelfDistance = 0.015;         // fingertips / distal joints of two fingers
constexpr double kWristDistance = 0.01;         // wrist and palm centre stay this far outside
constexpr double kHandsDistance = 0.02;         // keypoints of two hands
constexpr double kOpenFraction = 0.35;          // open pose = this fraction of the grasp angles
const std::array<float, 8> kBackOff = {0.f, 0.01f, 0.02f, 0.03f, 0.05f, 0.07f, 0.10f, 0.14f};

// Vertex sets and frames of one hand model, found on its rest mesh.
struct HandRig {
  torch::Tensor sample;       // [Ns] int64: every second vertex and the regions (penetration)
  torch::Tensor regions;      // [6, K] int64 pad vertices of thumb..pinky, then the palm
  torch::Tensor palm_centre;  // [3] canonical, mean of the wrist and the four MCPs
  torch::Tensor palm_normal;  // [3] unit, out of the palm (where the fingers curl to)
  torch::Tensor finger_dir;   // [3] unit, wrist -> middle MCP
};

torch::Tensor unit(const torch::Tensor& v) { return v / v.norm(2, -1, true).clamp_min(1e-9); }

HandRig make_rig(const hand::HandModel& model) {
  torch::NoGradGuard no_grad;
  HandRig rig;
  auto kp = model.rest_keypoints().to(torch::kFloat32).cpu();  // [21, 3]
  auto verts = model.template_vertices().to(torch::kFloat32).cpu();  // [V, 3]
  auto owner = model.skinning_weights().argmax(1).cpu();       // [V]
  rig.palm_centre = kp.index_select(0, torch::tensor({0, 1, 4, 7, 10})).mean(0);
  rig.finger_dir = unit(kp[hand::kMiddleMcp] - kp[hand::kWrist]);
  auto fist = model.forward_angles(hand::pose_angles("fist").unsqueeze(0)).keypoints[0];
  auto to_tips = fist.index({F::Slice(17, 21)}).mean(0) - rig.palm_centre;
  rig.palm_normal = unit(to_tips - (to_tips * rig.finger_dir).sum() * rig.finger_dir);
  rig.sample = torch::arange(0, verts.size(0), 2, torch::kInt64);

  auto axes = model.anatomy().axes().to(torch::kFloat32).cpu();  // [16, 3, 3]
  std::vector<torch::Tensor> regions;
  for (int c = 0; c < hand::kNumTips; ++c) {
    int distal = hand::tip_parents()[c];
    auto tip = kp[hand::kNumJoints + c];
    auto bone = unit(tip - kp[distal]);
    auto pad = unit(torch::cross(axes[distal].index({F::Slice(), 2}), bone, -1));
    auto rel = verts - tip;
    auto score = (rel * pad).sum(1) - 0.5 * (rel * bone).sum(1).abs();
    score = torch::where(owner == distal, score, torch::full_like(score, -1e9));
    regions.push_back(std::get<1>(score.topk(kRegionVertices)));
  }
  auto rel = verts - rig.palm_centre;
  auto normal_part = (rel * rig.palm_normal).sum(1);
  auto lateral = (rel - normal_part.unsqueeze(1) * rig.palm_normal).norm(2, 1);
  auto score = normal_part - 0.5 * lateral;
  score = torch::where(owner == 0, score, torch::full_like(score, -1e9));
  regions.push_back(std::get<1>(score.topk(kRegionVertices)));
  rig.regions = torch::stack(regions);  // [6, K]
  // The contact regions are pulled onto the surface, so their neighbours must be watched too.
  rig.sample = std::get<0>(torch::_unique(torch::cat({rig.sample, rig.regions.flatten()})));
  return rig;
}

// Pose parameters of one hand being optimised.
struct HandParams {
  torch::Tensor rot6d;    // [B, 6]
  torch::Tensor trans;    // [B, 3]
  torch::Tensor fingers;  // [B, 15, 3]
};

torch::Tensor full_angles(const torch::Tensor& fingers) {  // [B, 15, 3] -> [B, 16, 3]
  return torch::cat({torch::zeros({fingers.size(0), 1, 3}, fingers.options()), fingers}, 1);
}

hand::HandOutput pose_hand(const hand::HandModel& model, const torch::Tensor& rotation,
                           const torch::Tensor& translation, const torch::Tensor& angles) {
  auto rots = model.anatomy().to_rotations(angles);  // [B, 16, 3, 3]
  rots = torch::cat({rotation.unsqueeze(1), rots.index({F::Slice(), F::Slice(1)})}, 1);
  return model.forward(rots, translation);
}

// Signed distances used by a problem: every part at angle 0 (penetration), and the contact target.
struct ObjectField {
  const objects::Object* object;
  int part;
  bool whole;
  torch::Tensor full(const torch::Tensor& p) const {  // [B, N, 3] -> [B, N]
    return object->sdf_canonical(p, torch::zeros({p.size(0)}, p.options()));
  }
  torch::Tensor contact(const torch::Tensor& p) const {
    return whole ? full(p) : object->part_sdf(part, p);
  }
  // Outward unit normals of the contact target by central differences: [B, R, 3] -> [B, R, 3].
  torch::Tensor normals(const torch::Tensor& p) const {
    const double h = 0.002;
    auto offsets = torch::cat({torch::eye(3, p.options()), -torch::eye(3, p.options())}) * h;
    auto q = (p.unsqueeze(2) + offsets.view({1, 1, 6, 3})).reshape({p.size(0), -1, 3});
    auto d = contact(q).view({p.size(0), p.size(1), 6});
    return unit(d.index({F::Ellipsis, F::Slice(0, 3)}) - d.index({F::Ellipsis, F::Slice(3, 6)}));
  }
};

struct HandTerms {
  torch::Tensor energy;     // [B]
  torch::Tensor normals;    // [B, 6, 3] object normals at the regions, masked
  torch::Tensor keypoints;  // [B, 21, 3]
};

HandTerms hand_energy(const hand::HandModel& model, const HandRig& rig, const ObjectField& field,
                      const HandParams& p, const torch::Tensor& mask, const float table_row[4],
                      bool own_closure) {
  const int64_t B = p.trans.size(0);
  auto angles = full_angles(p.fingers);
  auto out = pose_hand(model, geometry::rot6d_to_matrix(p.rot6d), p.trans, angles);
  auto vs = out.vertices.index_select(1, rig.sample);  // [B, Ns, 3]
  auto e_pen = torch::relu(kPenetrationMargin - field.full(vs)).sum(1);
  auto zrow = torch::tensor({table_row[0], table_row[1], table_row[2]}).view({3, 1});
  auto z = vs.matmul(zrow).squeeze(-1) + table_row[3];  // [B, Ns] height above the table
  auto e_table = torch::relu(kTableMargin - z).sum(1);

  auto vr = out.vertices.index_select(1, rig.regions.flatten());  // [B, 6K, 3]
  auto dist = field.contact(vr).view({B, kNumRegions, kRegionVertices}).abs().amin(2);  // [B, 6]
  auto e_dis = (dist * mask).sum(1);
  auto centres = vr.view({B, kNumRegions, kRegionVertices, 3}).mean(2);  // [B, 6, 3]
  auto normals = field.normals(centres) * mask.unsqueeze(-1);
  auto e_fc = own_closure ? normals.sum(1).pow(2).sum(-1) / mask.sum(1).clamp_min(1)
                          : torch::zeros({B});

  static const auto kSelfIdx = torch::tensor({16, 17, 18, 19, 20, 15, 3, 6, 12, 9});
  static const auto kFinger = torch::tensor({0, 1, 2, 3, 4, 0, 1, 2, 3, 4});
  static const auto kOther = (kFinger.view({-1, 1}) != kFinger.view({1, -1})).to(torch::kFloat32);
  auto ks = out.keypoints.index_select(1, kSelfIdx);  // [B, 10, 3]
  auto e_self = (torch::relu(kSelfDistance - torch::cdist(ks, ks)) * kOther).sum({1, 2}) * 0.5;

  auto e_joint = model.anatomy().limit_violation(angles);
  static const auto kPip = torch::tensor({2, 5, 8, 11});
  auto bend = angles.index({F::Slice(), F::Slice(), 2});  // [B, 16]
  auto e_couple = (bend.index_select(1, kPip + 1) - 0.67 * bend.index_select(1, kPip)).pow(2).sum(1);

  auto palm = out.keypoints.index_select(1, torch::tensor({0, 1, 4, 7, 10})).mean(1, true);
  auto anchors = torch::cat({out.keypoints.index({F::Slice(), F::Slice(0, 1)}), palm}, 1);
  auto e_wrist = torch::relu(kWristDistance - field.full(anchors)).sum(1);

  auto energy = kWContact * e_dis + kWPenetration * e_pen + kWTable * e_table + kWClosure * e_fc +
                kWJoints * e_joint + kWSelf * e_self + kWWrist * e_wrist + kWCoupling * e_couple;
  return {energy, normals, out.keypoints};
}

}  // namespace

Placement place_palm(const hand::HandModel& model, const torch::Tensor& point,
                     const torch::Tensor& normal, float distance, float roll) {
  auto rig = make_rig(model);
  auto n = unit(normal.to(torch::kFloat32));
  auto a1 = rig.palm_normal;
  auto a2 = unit(rig.finger_dir - (rig.finger_dir * a1).sum() * a1);
  auto A = torch::stack({a1, a2, torch::cross(a1, a2, -1)}, 1);  // [3, 3] columns
  auto ref = std::abs(n[2].item<float>()) < 0.9f ? torch::tensor({0.f, 0.f, 1.f})
                                                 : torch::tensor({1.f, 0.f, 0.f});
  auto e1 = unit(torch::cross(n, ref, -1));
  auto e2 = torch::cross(n, e1, -1);
  auto u = std::cos(roll) * e1 + std::sin(roll) * e2;
  auto Bm = torch::stack({-n, u, torch::cross(-n, u, -1)}, 1);
  Placement out;
  out.rotation = Bm.mm(A.t());
  out.translation = point.to(torch::kFloat32) + distance * n - out.rotation.mv(rig.palm_centre);
  return out;
}

std::vector<std::optional<Grasp>> optimize_grasps(const objects::Object& object, GraspKind kind,
                                                  std::vector<HandProblem> hands,
                                                  const GraspOptions& options) {
  check(hands.size() == 1 || hands.size() == 2,
        "optimize_grasps: " + std::to_string(hands.size()) + " hands given; pass 1 or 2");
  const int64_t B = hands[0].translation.size(0);
  const auto& rest = object.rest_rotation();
  const float table_row[4] = {rest.m[2][0], rest.m[2][1], rest.m[2][2], object.rest_height()};

  std::vector<HandRig> rigs;
  std::vector<ObjectField> fields;
  std::vector<HandParams> params;
  std::vector<torch::optim::OptimizerParamGroup> groups;
  for (auto& h : hands) {
    check(h.model != nullptr && h.translation.size(0) == B,
          "optimize_grasps: every hand needs a model and " + std::to_string(B) + " candidates");
    rigs.push_back(make_rig(*h.model));
    fields.push_back({&object, h.part, h.whole_object});
    HandParams p;
    p.rot6d = geometry::matrix_to_rot6d(h.rotation).detach().clone().requires_grad_(true);
    p.trans = h.translation.detach().clone().requires_grad_(true);
    p.fingers = h.fingers.index({F::Slice(), F::Slice(1)}).detach().clone().requires_grad_(true);
    groups.emplace_back(std::vector<torch::Tensor>{p.rot6d},
                        std::make_unique<torch::optim::AdamOptions>(0.01));
    groups.emplace_back(std::vector<torch::Tensor>{p.trans},
                        std::make_unique<torch::optim::AdamOptions>(0.002));
    groups.emplace_back(std::vector<torch::Tensor>{p.fingers},
                        std::make_unique<torch::optim::AdamOptions>(0.02));
    params.push_back(p);
  }
  torch::optim::Adam adam(groups, torch::optim::AdamOptions(0.01));
  std::vector<double> base_lr;
  for (auto& g : adam.param_groups()) base_lr.push_back(g.options().get_lr());

  const bool joint_closure = kind == GraspKind::two_hand;
  auto total_energy = [&]() {
    torch::Tensor energy = torch::zeros({B});
    torch::Tensor normals;
    std::vector<torch::Tensor> keypoints;
    for (size_t i = 0; i < hands.size(); ++i) {
      auto t = hand_energy(*hands[i].model, rigs[i], fields[i], params[i], hands[i].region_mask,
                           table_row, !joint_closure);
      energy = energy + t.energy;
      normals = normals.defined() ? torch::cat({normals, t.normals}, 1) : t.normals;
      keypoints.push_back(t.keypoints);
    }
    if (joint_closure) {
      auto count = torch::cat({hands[0].region_mask, hands[1].region_mask}, 1).sum(1);
      energy = energy + kWClosure * normals.sum(1).pow(2).sum(-1) / count.clamp_min(1);
    }
    if (keypoints.size() == 2) {
      auto d = torch::cdist(keypoints[0], keypoints[1]);
      energy = energy + kWHands * torch::relu(kHandsDistance - d).sum({1, 2});
    }
    return energy;  // [B]
  };

  torch::Tensor energy;
  for (int step = 0; step < options.steps; ++step) {
    double scale = 1.0 - 0.8 * step / std::max(1, options.steps - 1);
    for (size_t g = 0; g < base_lr.size(); ++g)
      adam.param_groups()[g].options().set_lr(base_lr[g] * scale);
    adam.zero_grad();
    energy = total_energy();
    energy.sum().backward();
    adam.step();
  }
  torch::NoGradGuard no_grad;
  energy = total_energy();

  // Re-measure on the full mesh with the angles inside their limits.
  const float thr = options.contact_threshold_m;
  std::vector<std::vector<HandGrasp>> result(B);
  std::vector<bool> ok(B, true);
  std::vector<torch::Tensor> all_keypoints;
  for (size_t i = 0; i < hands.size(); ++i) {
    const auto& model = *hands[i].model;
    auto angles = model.anatomy().clamp(full_angles(params[i].fingers));
    angles.index_put_({F::Slice(), 0}, 0.0);
    auto R = geometry::rot6d_to_matrix(params[i].rot6d);
    auto out = pose_hand(model, R, params[i].trans, angles);
    auto pen = torch::relu(-fields[i].full(out.vertices)).amax(1);  // [B]
    auto dc = fields[i].contact(out.vertices).abs();                 // [B, V]
    auto touching = (dc < thr).sum(1);
    auto region = dc.index_select(1, rigs[i].regions.flatten()).view({B, kNumRegions, -1}).amin(2);
    auto mask = hands[i].region_mask;
    auto hit = ((region < thr).to(torch::kFloat32) * mask).sum(1);
    auto fraction = hit / mask.sum(1).clamp_min(1);
    auto wrist = fields[i].full(out.keypoints.index({F::Slice(), F::Slice(0, 1)})).squeeze(1);
    all_keypoints.push_back(out.keypoints);

    // Open pose backed off along the approach direction: the clearance is the smallest back-off
    // from which every larger one (up to 14 cm) stays out of the object.
    auto approach = -R.matmul(rigs[i].palm_normal);  // [B, 3]
    auto open = angles * kOpenFraction;
    const int64_t D = kBackOff.size();
    auto offs = torch::tensor(std::vector<float>(kBackOff.begin(), kBackOff.end()));
    auto t_back = (params[i].trans.unsqueeze(1) + offs.view({1, D, 1}) * approach.unsqueeze(1))
                      .reshape({B * D, 3});
    auto back = pose_hand(model, R.repeat_interleave(D, 0), t_back, open.repeat_interleave(D, 0));
    auto back_pen = torch::relu(-fields[i].full(back.vertices.index_select(1, rigs[i].sample)))
                        .amax(1).view({B, D});
    auto clear = (back_pen <= options.max_penetration_m).flip(1).cumprod(1).flip(1);  // [B, D]

    int need = std::min<int>(options.min_contact_regions, mask.sum(1).min().item<int>());
    for (int64_t b = 0; b < B; ++b) {
      int first_clear = -1;
      for (int64_t d = 0; d < D; ++d)
        if (clear[b][d].item<int64_t>()) { first_clear = static_cast<int>(d); break; }
      if (pen[b].item<float>() > options.max_penetration_m || hit[b].item<float>() < need ||
          wrist[b].item<float>() <= 0 || first_clear < 0) {
        ok[b] = false;
        continue;
      }
      HandGrasp g;
      g.side = model.side();
      g.part = hands[i].part;
      g.angles = angles[b].contiguous();
      g.rotation = R[b].contiguous();
      g.translation = params[i].trans[b].detach().contiguous();
      g.open_angles = open[b].contiguous();
      g.approach = approach[b].contiguous();
      g.clearance_m = kBackOff[first_clear];
      g.max_penetration_m = pen[b].item<float>();
      g.contact_fraction = fraction[b].item<float>();
      g.contact_vertices = static_cast<int>(touching[b].item<int64_t>());
      result[b].push_back(std::move(g));
    }
  }
  if (all_keypoints.size() == 2) {
    auto gap = torch::cdist(all_keypoints[0], all_keypoints[1]).amin({1, 2});
    for (int64_t b = 0; b < B; ++b)
      if (gap[b].item<float>() < 0.5 * kHandsDistance) ok[b] = false;
  }
  std::vector<std::optional<Grasp>> grasps(B);
  for (int64_t b = 0; b < B; ++b) {
    if (!ok[b]) continue;
    grasps[b] = Grasp{kind, std::move(result[b]), energy[b].item<float>()};
  }
  return grasps;
}

}  // namespace hoi::synth::detail

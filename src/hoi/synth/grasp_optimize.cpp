// The grasp optimiser: candidates start with the palm facing the surface; a contact schedule
// first settles the palm (fingers held open), then closes the fingers onto the surface, with
// Adam minimising contact + penetration + force-closure + joint-limit + self-collision energies
// through the hand's skinning (a vertex subset) and the object's signed distance; the survivors
// are re-measured on the full mesh (with a small repair: backing off or opening slightly).
#include "hoi/synth/grasp_optimize.h"

#include <torch/optim/adam.h>

#include <array>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <mutex>

#include "hoi/core/error.h"
#include "hoi/geometry/rotation.h"
#include "hoi/hand/poses.h"
#include "hoi/hand/skinning.h"

namespace hoi::synth::detail {
namespace {

namespace F = torch::indexing;
constexpr int kRegionVertices = 6;  // vertices per contact region
constexpr int kPalm = 5;            // region index of the palm

// Energy weights (metres and radians in, DexGraspNet's proportions; see docs/grasps.md).
constexpr double kWContact = 300, kWPenetration = 1000, kWTable = 1000, kWClosure = 2, kWJoints = 10, kWSelf = 100,
                 kWWrist = 100, kWCoupling = 1, kWHands = 100, kWAlign = 1, kWOppose = 4;
constexpr double kPenetrationMargin = 0.0015;  // sampled vertices are pushed this far out
constexpr double kTableMargin = 0.003;         // and this far above the support plane
constexpr double kSelfDistance = 0.015;        // fingertips / distal joints of two fingers
constexpr double kWristDistance = 0.01;        // wrist and palm centre stay this far outside
constexpr double kHandsDistance = 0.02;        // keypoints of two hands
constexpr double kOpenFraction = 0.35;         // open pose = this fraction of the grasp angles
constexpr double kSettleFraction = 0.0;        // share of the steps that settle by gradient (off:
                                               // settle_and_close does it)
constexpr double kPolishFraction = 0.0;        // share of the last steps on every vertex (off)
constexpr double kPolishPenetration = 3;       // penetration weight factor while polishing
constexpr int kSampleStride = 3;               // every 3rd vertex is watched for penetration
constexpr double kSettleDepth = 0.0005;        // settling stops before this penetration
constexpr double kCloseDepth = 0.001;          // a closing finger stops before this one
constexpr double kCloseContact = 0.002;        // and at the first level this close
constexpr double kCloseGain = 1.6;             // fingers close toward this x the style's preset
constexpr float kTableTolerance = 0.0005f;     // accepted: no full-mesh vertex lower than this
constexpr float kOpposeMax = -0.4f;            // two_hand: approach directions' dot at most
constexpr float kPalmGapMin = 0.08f;           // two_hand: palm centres at least this far apart
const std::array<float, 8> kBackOff = {0.f, 0.01f, 0.02f, 0.03f, 0.05f, 0.07f, 0.10f, 0.14f};
// Repairs tried in order on the full mesh when the optimised pose fails a check: back off along
// the approach (metres) and scale the finger angles toward rest.
const std::array<std::pair<float, float>, 6> kRepairs = {
    {{0.f, 1.f}, {0.001f, 1.f}, {0.f, 0.94f}, {0.0015f, 0.9f}, {0.0025f, 0.9f}, {0.0035f, 0.85f}}};

// Vertex sets and frames of one hand model, found on its rest mesh.
// Hand vertices skinned while optimising (penetration, contacts).
struct VertexSet {
  torch::Tensor index;       // [Ns] int64 into the mesh
  torch::Tensor region_pos;  // [6K] int64: where the region vertices sit inside `index`
  torch::Tensor rest;        // [Ns, 3] rest positions
  torch::Tensor weights;     // [Ns, 16]
};

struct HandRig {
  torch::Tensor sample;         // [Ns] int64: every 3rd vertex and the regions (penetration)
  torch::Tensor regions;        // [6, K] int64 pad vertices of thumb..pinky, then the palm
  VertexSet coarse;             // `sample`: the optimisation
  torch::Tensor coarse_finger;  // [Ns] int64: finger (0 thumb .. 4 pinky) owning the vertex, -1 palm
  VertexSet fine;               // every vertex: the polish phase
  torch::Tensor rest_joints;    // [16, 3]
  torch::Tensor rest_tips;      // [5, 3]
  torch::Tensor palm_centre;    // [3] canonical, mean of the wrist and the four MCPs
  torch::Tensor palm_normal;    // [3] unit, out of the palm (where the fingers curl to)
  torch::Tensor finger_dir;     // [3] unit, wrist -> middle MCP
};

torch::Tensor unit(const torch::Tensor& v) { return v / v.norm(2, -1, true).clamp_min(1e-9); }

HandRig make_rig_uncached(const hand::HandModel& model) {
  torch::NoGradGuard no_grad;
  HandRig rig;
  auto kp = model.rest_keypoints().to(torch::kFloat32).cpu();        // [21, 3]
  auto verts = model.template_vertices().to(torch::kFloat32).cpu();  // [V, 3]
  auto weights = model.skinning_weights().to(torch::kFloat32).cpu();
  auto owner = weights.argmax(1);  // [V]
  rig.palm_centre = kp.index_select(0, torch::tensor({0, 1, 4, 7, 10})).mean(0);
  rig.finger_dir = unit(kp[hand::kMiddleMcp] - kp[hand::kWrist]);
  auto fist = model.forward_angles(hand::pose_angles("fist").unsqueeze(0)).keypoints[0];
  auto to_tips = fist.index({F::Slice(17, 21)}).mean(0) - rig.palm_centre;
  rig.palm_normal = unit(to_tips - (to_tips * rig.finger_dir).sum() * rig.finger_dir);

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
  // The contact regions are pulled onto the surface, so they are watched too.
  auto every = torch::arange(0, verts.size(0), kSampleStride, torch::kInt64);
  rig.sample = std::get<0>(torch::_unique(torch::cat({every, rig.regions.flatten()})));
  auto vertex_set = [&](const torch::Tensor& index) {
    VertexSet set;
    set.index = index;
    auto where = torch::full({verts.size(0)}, -1, torch::kInt64);
    where.index_put_({index}, torch::arange(index.size(0), torch::kInt64));
    set.region_pos = where.index_select(0, rig.regions.flatten());
    set.rest = verts.index_select(0, index).contiguous();
    set.weights = weights.index_select(0, index).contiguous();
    return set;
  };
  rig.coarse = vertex_set(rig.sample);
  auto finger_of_joint = torch::full({hand::kNumJoints}, -1, torch::kInt64);
  for (int c = 0; c < hand::kNumTips; ++c) {
    int distal = hand::tip_parents()[c];
    for (int j = distal - 2; j <= distal; ++j) finger_of_joint[j] = c;
  }
  rig.coarse_finger = finger_of_joint.index_select(0, owner.index_select(0, rig.sample));
  rig.fine = vertex_set(torch::arange(verts.size(0), torch::kInt64));
  rig.rest_joints = model.rest_joints().to(torch::kFloat32).cpu();
  rig.rest_tips = kp.index({F::Slice(hand::kNumJoints, hand::kNumKeypoints)}).contiguous();
  return rig;
}

// Rigs are derived from the model alone; built once per model (they cost a forward pass).
const HandRig& make_rig(const hand::HandModel& model) {
  static std::mutex mutex;
  static std::map<std::pair<const hand::HandModel*, const void*>, std::unique_ptr<HandRig>> rigs;
  std::lock_guard<std::mutex> lock(mutex);
  auto& r = rigs[{&model, model.template_vertices().data_ptr()}];
  if (!r) r = std::make_unique<HandRig>(make_rig_uncached(model));
  return *r;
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

torch::Tensor joint_rotations(const hand::HandModel& model, const torch::Tensor& rotation,
                              const torch::Tensor& angles) {
  auto rots = model.anatomy().to_rotations(angles);  // [B, 16, 3, 3]
  return torch::cat({rotation.unsqueeze(1), rots.index({F::Slice(), F::Slice(1)})}, 1);
}

hand::HandOutput pose_hand(const hand::HandModel& model, const torch::Tensor& rotation,
                           const torch::Tensor& translation, const torch::Tensor& angles) {
  return model.forward(joint_rotations(model, rotation, angles), translation);
}

// The rig's vertex sample and the 21 keypoints, by the same kinematics and blend skinning as the
// models' forward() (without MANO's pose correctives, which the final full-mesh check includes).
struct SampledHand {
  torch::Tensor vertices;   // [B, Ns, 3]
  torch::Tensor keypoints;  // [B, 21, 3]
};
SampledHand pose_sample(const hand::HandModel& model, const HandRig& rig, const VertexSet& set,
                        const torch::Tensor& rotation, const torch::Tensor& translation, const torch::Tensor& angles) {
  auto fk = hand::forward_kinematics(joint_rotations(model, rotation, angles), rig.rest_joints);
  auto t = translation.unsqueeze(1);
  SampledHand out;
  out.vertices = hand::skin_vertices(fk, rig.rest_joints, set.rest, set.weights) + t;
  out.keypoints = torch::cat({fk.positions, hand::attach_tips(fk, rig.rest_joints, rig.rest_tips)}, 1) + t;
  return out;
}

// Signed distances used by a problem: every part at angle 0 (penetration), and the contact target.
struct ObjectField {
  const objects::Object* object;
  int part;
  bool whole;
  torch::Tensor full(const torch::Tensor& p) const {  // [B, N, 3] -> [B, N]
    return object->sdf_canonical(p, torch::zeros({p.size(0)}, p.options()));
  }
  torch::Tensor contact(const torch::Tensor& p) const { return whole ? full(p) : object->part_sdf(part, p); }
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
  torch::Tensor approach;   // [B, 3] unit, object -> palm
};

// The regions pulled to the surface while the palm settles: the palm for power-like masks, the
// fingers other than the thumb for precision-like ones (no palm).
torch::Tensor settle_mask(const torch::Tensor& mask) {               // [B, 6]
  auto palm = mask.index({F::Slice(), F::Slice(kPalm, kPalm + 1)});  // [B, 1]
  auto only_palm = torch::zeros_like(mask);
  only_palm.index_put_({F::Slice(), kPalm}, 1.0);
  auto no_thumb = mask.clone();
  no_thumb.index_put_({F::Slice(), 0}, 0.0);
  return torch::where(palm > 0, only_palm, no_thumb);
}

// The contact schedule: settle the palm (fingers held), close the fingers, polish on every vertex.
enum class Phase { settle, close, polish };

HandTerms hand_energy(const hand::HandModel& model, const HandRig& rig, const ObjectField& field, const HandParams& p,
                      const torch::Tensor& mask, const float table_row[4], bool own_closure, Phase phase) {
  const int64_t B = p.trans.size(0);
  const bool settling = phase == Phase::settle;
  const VertexSet& set = phase == Phase::polish ? rig.fine : rig.coarse;
  auto fingers = settling ? p.fingers.detach() : p.fingers;
  auto angles = full_angles(fingers);
  auto R = geometry::rot6d_to_matrix(p.rot6d);
  auto out = pose_sample(model, rig, set, R, p.trans, angles);
  const auto& vs = out.vertices;  // [B, Ns, 3]
  auto e_pen =
      torch::relu(kPenetrationMargin - field.full(vs)).sum(1) * (phase == Phase::polish ? kPolishPenetration : 1.0);
  auto zrow = torch::tensor({table_row[0], table_row[1], table_row[2]}).view({3, 1});
  auto z = vs.matmul(zrow).squeeze(-1) + table_row[3];  // [B, Ns] height above the table
  auto e_table = torch::relu(kTableMargin - z).sum(1);

  auto active = settling ? settle_mask(mask) : mask;
  auto vr = vs.index_select(1, set.region_pos);                                         // [B, 6K, 3]
  auto dist = field.contact(vr).view({B, kNumRegions, kRegionVertices}).abs().amin(2);  // [B, 6]
  auto e_dis = (dist * active).sum(1);
  auto centres = vr.view({B, kNumRegions, kRegionVertices, 3}).mean(2);  // [B, 6, 3]
  torch::Tensor normals, e_fc = torch::zeros({B}), e_align = torch::zeros({B});
  auto palm_normal = R.matmul(rig.palm_normal);  // [B, 3] world direction out of the palm
  if (settling) {
    // The palm (or the pinch) faces the surface: palm normal against the object's normal.
    auto n = field.normals(centres.index({F::Slice(), F::Slice(kPalm, kPalm + 1)})).squeeze(1);
    e_align = 1 + (palm_normal * n).sum(-1);
    normals = torch::zeros({B, kNumRegions, 3});
  } else {
    normals = field.normals(centres) * mask.unsqueeze(-1);
    if (own_closure) e_fc = normals.sum(1).pow(2).sum(-1) / mask.sum(1).clamp_min(1);
  }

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

  auto energy = kWContact * e_dis + kWPenetration * e_pen + kWTable * e_table + kWClosure * e_fc + kWJoints * e_joint +
                kWSelf * e_self + kWWrist * e_wrist + kWCoupling * e_couple + kWAlign * e_align;
  return {energy, normals, out.keypoints, -palm_normal};
}

bool debug() {
  static const bool on = std::getenv("HOI_GRASP_DEBUG") != nullptr;
  return on;
}

// The contact schedule's first two stages, without gradients. Settle: the hand (fingers as given)
// slides along its approach direction to the closest distance at which no sampled vertex is more
// than kSettleDepth inside the object or below the table. Close: every finger whose region is in
// `mask` curls from the given angles toward `close` and stops at the first level at which it
// touches (before it would penetrate), or at the last level when it touches nothing.
void settle_and_close(const hand::HandModel& model, const HandRig& rig, const ObjectField& field,
                      const float table_row[4], const torch::Tensor& mask, const torch::Tensor& R, torch::Tensor& trans,
                      torch::Tensor& angles, const torch::Tensor& close) {
  torch::NoGradGuard no_grad;
  const int64_t B = trans.size(0);
  auto zrow = torch::tensor({table_row[0], table_row[1], table_row[2]}).view({3, 1});
  auto approach = -R.matmul(rig.palm_normal);  // [B, 3]
  // Settle: offsets from 3 cm further out to 6 cm further in, 2.5 mm apart.
  const int L = 37;
  auto offs = torch::linspace(0.03, -0.06, L);  // along the approach
  auto t_all = (trans.unsqueeze(1) + offs.view({1, L, 1}) * approach.unsqueeze(1)).reshape({B * L, 3});
  auto out = pose_sample(model, rig, rig.coarse, R.repeat_interleave(L, 0), t_all, angles.repeat_interleave(L, 0));
  auto sd = field.full(out.vertices).view({B, L, -1});
  auto z = (out.vertices.matmul(zrow).squeeze(-1) + table_row[3]).view({B, L, -1});
  auto bad = ((sd < -kSettleDepth) | (z < 0)).any(2);  // [B, L]
  // The first bad level stops the slide; the level before it is kept (0 when the first is bad).
  auto first_bad = torch::where(bad.any(1), bad.to(torch::kInt64).argmax(1), torch::full({B}, L, torch::kInt64));
  auto level = (first_bad - 1).clamp_min(0);
  trans = trans + offs.index_select(0, level).unsqueeze(1) * approach;

  // Close: K levels from the given angles to `close`.
  const int K = 12;
  auto ts = torch::linspace(1.0 / K, 1.0, K);  // [K]
  auto a_all = (angles.unsqueeze(1) + ts.view({1, K, 1, 1}) * (close - angles).unsqueeze(1))
                   .reshape({B * K, hand::kNumJoints, 3});
  out = pose_sample(model, rig, rig.coarse, R.repeat_interleave(K, 0), trans.repeat_interleave(K, 0), a_all);
  sd = field.full(out.vertices).view({B, K, -1});  // [B, K, Ns]
  auto zc = (out.vertices.matmul(zrow).squeeze(-1) + table_row[3]).view({B, K, -1});
  auto result = angles.clone();
  for (int c = 0; c < hand::kNumTips; ++c) {
    auto mine = (rig.coarse_finger == c).nonzero().flatten();
    auto d = sd.index_select(2, mine);                                            // [B, K, n]
    auto pen = (d < -kCloseDepth) | (zc.index_select(2, mine) < 0).any(2, true);  // table too
    auto penetrates = pen.any(2);                                                 // [B, K]
    auto touches = (d.amin(2) < kCloseContact);                                   // [B, K]
    // Stop at the first touching level unless it penetrates (then the level before), and
    // before the first penetrating level in any case.
    auto first_pen =
        torch::where(penetrates.any(1), penetrates.to(torch::kInt64).argmax(1), torch::full({B}, K, torch::kInt64));
    auto first_touch =
        torch::where(touches.any(1), touches.to(torch::kInt64).argmax(1), torch::full({B}, K - 1, torch::kInt64));
    auto stop = torch::minimum(first_touch, first_pen - 1);  // -1: do not move
    auto t = torch::where(stop >= 0, ts.index_select(0, stop.clamp_min(0)), torch::zeros({B}));
    t = t * (mask.index({F::Slice(), c}) > 0).to(torch::kFloat32);
    int distal = hand::tip_parents()[c];
    auto js = torch::arange(distal - 2, distal + 1);
    auto a0 = angles.index_select(1, js), a1 = close.index_select(1, js);
    result.index_put_({F::Slice(), F::Slice(distal - 2, distal + 1)}, a0 + t.view({B, 1, 1}) * (a1 - a0));
  }
  angles = result;
}

}  // namespace

Placement place_palm(const hand::HandModel& model, const torch::Tensor& point, const torch::Tensor& normal,
                     float distance, float roll) {
  const auto& rig = make_rig(model);
  auto n = unit(normal.to(torch::kFloat32));
  auto a1 = rig.palm_normal;
  auto a2 = unit(rig.finger_dir - (rig.finger_dir * a1).sum() * a1);
  auto A = torch::stack({a1, a2, torch::cross(a1, a2, -1)}, 1);  // [3, 3] columns
  auto ref = std::abs(n[2].item<float>()) < 0.9f ? torch::tensor({0.f, 0.f, 1.f}) : torch::tensor({1.f, 0.f, 0.f});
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
                                                  std::vector<HandProblem> hands, const GraspOptions& options) {
  check(hands.size() == 1 || hands.size() == 2,
        "optimize_grasps: " + std::to_string(hands.size()) + " hands given; pass 1 or 2");
  const int64_t B = hands[0].translation.size(0);
  const auto& rest = object.rest_rotation();
  const float table_row[4] = {rest.m[2][0], rest.m[2][1], rest.m[2][2], object.rest_height()};

  std::vector<const HandRig*> rigs;
  std::vector<ObjectField> fields;
  std::vector<HandParams> params;
  std::vector<torch::optim::OptimizerParamGroup> groups;
  for (auto& h : hands) {
    check(h.model != nullptr && h.translation.size(0) == B,
          "optimize_grasps: every hand needs a model and " + std::to_string(B) + " candidates");
    rigs.push_back(&make_rig(*h.model));
    fields.push_back({&object, h.part, h.whole_object});
    // Contact schedule, stages 1 and 2: settle the palm, then close the fingers.
    auto trans0 = h.translation.clone();
    auto angles0 = h.fingers.clone();
    {
      torch::NoGradGuard no_grad;
      const bool power_like = (h.region_mask.index({F::Slice(), kPalm}) > 0).all().item<bool>();
      auto preset = hand::pose_angles(power_like ? "power" : "precision").to(torch::kFloat32);
      auto close = h.model->anatomy().clamp((preset * kCloseGain).unsqueeze(0)).expand_as(angles0);
      settle_and_close(*h.model, *rigs.back(), fields.back(), table_row, h.region_mask, h.rotation, trans0, angles0,
                       close.contiguous());
    }
    HandParams p;
    p.rot6d = geometry::matrix_to_rot6d(h.rotation).detach().clone().requires_grad_(true);
    p.trans = trans0.detach().clone().requires_grad_(true);
    p.fingers = angles0.index({F::Slice(), F::Slice(1)}).detach().clone().requires_grad_(true);
    groups.emplace_back(std::vector<torch::Tensor>{p.rot6d}, std::make_unique<torch::optim::AdamOptions>(0.01));
    groups.emplace_back(std::vector<torch::Tensor>{p.trans}, std::make_unique<torch::optim::AdamOptions>(0.002));
    groups.emplace_back(std::vector<torch::Tensor>{p.fingers}, std::make_unique<torch::optim::AdamOptions>(0.02));
    params.push_back(p);
  }
  torch::optim::Adam adam(groups, torch::optim::AdamOptions(0.01));
  std::vector<double> base_lr;
  for (auto& g : adam.param_groups()) base_lr.push_back(g.options().get_lr());

  const bool two = hands.size() == 2;
  const bool joint_closure = kind == GraspKind::two_hand;
  auto total_energy = [&](Phase phase) {
    const bool settling = phase == Phase::settle;
    torch::Tensor energy = torch::zeros({B});
    torch::Tensor normals;
    std::vector<torch::Tensor> keypoints, approach;
    for (size_t i = 0; i < hands.size(); ++i) {
      auto t = hand_energy(*hands[i].model, *rigs[i], fields[i], params[i], hands[i].region_mask, table_row,
                           !joint_closure, phase);
      energy = energy + t.energy;
      normals = normals.defined() ? torch::cat({normals, t.normals}, 1) : t.normals;
      keypoints.push_back(t.keypoints);
      approach.push_back(t.approach);
    }
    if (joint_closure && !settling) {
      auto count = torch::cat({hands[0].region_mask, hands[1].region_mask}, 1).sum(1);
      energy = energy + kWClosure * normals.sum(1).pow(2).sum(-1) / count.clamp_min(1);
    }
    if (joint_closure)  // palms on opposite sides: approach directions opposed
      energy = energy + kWOppose * (1 + (approach[0] * approach[1]).sum(-1));
    if (two) {
      auto d = torch::cdist(keypoints[0], keypoints[1]);
      energy = energy + kWHands * torch::relu(kHandsDistance - d).sum({1, 2});
    }
    return energy;  // [B]
  };

  const int settle_steps = static_cast<int>(std::lround(kSettleFraction * options.steps));
  const int polish_steps = static_cast<int>(std::lround(kPolishFraction * options.steps));
  const int close_end = options.steps - polish_steps;
  for (int step = 0; step < options.steps; ++step) {
    const Phase phase = step < settle_steps ? Phase::settle : step < close_end ? Phase::close : Phase::polish;
    // The settle phase decays its learning rates linearly to 20 %, and so do close + polish.
    int begin = phase == Phase::settle ? 0 : settle_steps;
    int len = phase == Phase::settle ? settle_steps : options.steps - settle_steps;
    double scale = 1.0 - 0.8 * (step - begin) / std::max(1, len - 1);
    for (size_t g = 0; g < base_lr.size(); ++g) {
      // Settling moves the hand faster with the fingers held; closing moves the fingers.
      double factor = (g % 3 == 2) ? (phase == Phase::settle ? 0.0 : 1.0) : (phase == Phase::settle ? 1.5 : 0.6);
      adam.param_groups()[g].options().set_lr(base_lr[g] * scale * factor);
    }
    adam.zero_grad();
    auto energy = total_energy(phase);
    energy.sum().backward();
    adam.step();
  }
  torch::NoGradGuard no_grad;
  auto energy = total_energy(Phase::polish);

  // Re-measure on the full mesh with the angles inside their limits; a failing pose gets the
  // repairs in order (backed off along the approach, fingers opened a little), first pass kept.
  const float thr = options.contact_threshold_m;
  const int64_t D = kBackOff.size();
  std::vector<std::vector<HandGrasp>> result(B, std::vector<HandGrasp>(hands.size()));
  std::vector<std::vector<torch::Tensor>> hit_normals(B);
  std::vector<bool> ok(B, true);
  std::vector<torch::Tensor> all_keypoints, palm_centres;
  std::array<int, 8> reasons{};  // debug: pen, contacts, wrist, clearance, table, pairs
  for (size_t i = 0; i < hands.size(); ++i) {
    const auto& model = *hands[i].model;
    const auto& rig = *rigs[i];
    auto base_angles = model.anatomy().clamp(full_angles(params[i].fingers));
    base_angles.index_put_({F::Slice(), 0}, 0.0);
    auto R = geometry::rot6d_to_matrix(params[i].rot6d);
    auto approach = -R.matmul(rig.palm_normal);  // [B, 3]
    auto mask = hands[i].region_mask;
    // Each hand of a two-hand grasp needs one region less (at least 2): a thin slab or a lid edge
    // leaves little room for three, and the other hand shares the load.
    int need = std::min<int>(options.min_contact_regions, mask.sum(1).min().item<int>());
    if (two) need = std::max(std::min(need, 2), need - 1);
    auto zrow = torch::tensor({table_row[0], table_row[1], table_row[2]}).view({3, 1});
    std::vector<bool> done(B, false);
    std::vector<int> why(B, 0);
    torch::Tensor kp_final = torch::zeros({B, hand::kNumKeypoints, 3});
    for (const auto& [back, open_scale] : kRepairs) {
      auto trans = params[i].trans + back * approach;
      auto angles = base_angles * open_scale;
      auto out = pose_hand(model, R, trans, angles);
      auto sd = fields[i].full(out.vertices);                                        // [B, V]
      auto pen = torch::relu(-sd).amax(1);                                           // [B]
      auto dc = fields[i].whole ? sd.abs() : fields[i].contact(out.vertices).abs();  // [B, V]
      auto touching = (dc < thr).sum(1);
      auto rv = out.vertices.index_select(1, rig.regions.flatten());
      auto region = dc.index_select(1, rig.regions.flatten()).view({B, kNumRegions, -1}).amin(2);
      auto hits = (region < thr).to(torch::kFloat32) * mask;  // [B, 6]
      auto hit = hits.sum(1);
      auto fraction = hit / mask.sum(1).clamp_min(1);
      auto normals = fields[i].normals(rv.view({B, kNumRegions, kRegionVertices, 3}).mean(2));
      auto wrist = fields[i].full(out.keypoints.index({F::Slice(), F::Slice(0, 1)})).squeeze(1);
      auto low = (out.vertices.matmul(zrow).squeeze(-1) + table_row[3]).amin(1);  // [B]
      // Open pose backed off along the approach direction: the clearance is the smallest
      // back-off from which every larger one (up to 14 cm) stays out of the object.
      auto open = angles * kOpenFraction;
      auto offs = torch::tensor(std::vector<float>(kBackOff.begin(), kBackOff.end()));
      auto t_back = (trans.unsqueeze(1) + offs.view({1, D, 1}) * approach.unsqueeze(1)).reshape({B * D, 3});
      auto back_out =
          pose_sample(model, rig, rig.coarse, R.repeat_interleave(D, 0), t_back, open.repeat_interleave(D, 0));
      auto back_pen = torch::relu(-fields[i].full(back_out.vertices)).amax(1).view({B, D});
      auto clear = (back_pen <= options.max_penetration_m).flip(1).cumprod(1).flip(1);  // [B, D]

      for (int64_t b = 0; b < B; ++b) {
        if (done[b]) continue;
        int first_clear = -1;
        for (int64_t d = 0; d < D; ++d)
          if (clear[b][d].item<int64_t>()) {
            first_clear = static_cast<int>(d);
            break;
          }
        int reason = pen[b].item<float>() > options.max_penetration_m ? 1
                     : hit[b].item<float>() < need                    ? 2
                     : wrist[b].item<float>() <= 0                    ? 3
                     : first_clear < 0                                ? 4
                     : low[b].item<float>() < -kTableTolerance        ? 5
                                                                      : 0;
        if (reason) {
          if (!why[b]) why[b] = reason;
          continue;
        }
        done[b] = true;
        HandGrasp& g = result[b][i];
        g.side = model.side();
        g.part = hands[i].part;
        g.angles = angles[b].contiguous();
        g.rotation = R[b].contiguous();
        g.translation = trans[b].detach().contiguous();
        g.open_angles = open[b].contiguous();
        g.approach = approach[b].contiguous();
        g.clearance_m = kBackOff[first_clear];
        g.max_penetration_m = pen[b].item<float>();
        g.contact_fraction = fraction[b].item<float>();
        g.contact_vertices = static_cast<int>(touching[b].item<int64_t>());
        g.contact_regions = 0;
        for (int r = 0; r < kNumRegions; ++r)
          if (hits[b][r].item<float>() > 0) {
            g.contact_regions |= 1 << r;
            hit_normals[b].push_back(normals[b][r]);
          }
        kp_final[b] = out.keypoints[b];
      }
    }
    for (int64_t b = 0; b < B; ++b)
      if (!done[b]) {
        ok[b] = false;
        ++reasons[why[b]];
      }
    all_keypoints.push_back(kp_final);
    palm_centres.push_back(kp_final.index_select(1, torch::tensor({0, 1, 4, 7, 10})).mean(1));
  }
  if (two) {
    auto gap = torch::cdist(all_keypoints[0], all_keypoints[1]).amin({1, 2});
    auto palm_gap = (palm_centres[0] - palm_centres[1]).norm(2, -1);
    for (int64_t b = 0; b < B; ++b) {
      if (!ok[b]) continue;
      bool bad = gap[b].item<float>() < 0.5 * kHandsDistance;
      if (kind == GraspKind::two_hand)
        bad = bad || (result[b][0].approach * result[b][1].approach).sum().item<float>() > kOpposeMax ||
              palm_gap[b].item<float>() < kPalmGapMin;
      if (bad) {
        ok[b] = false;
        ++reasons[6];
      }
    }
  }
  if (debug()) {
    int n = 0;
    for (int64_t b = 0; b < B; ++b) n += ok[b];
    std::fprintf(stderr,
                 "[grasp] %s %s: %d/%lld ok; rejected pen %d contacts %d wrist %d clearance %d "
                 "table %d pair %d\n",
                 object.name().c_str(), to_string(kind), n, static_cast<long long>(B), reasons[1], reasons[2],
                 reasons[3], reasons[4], reasons[5], reasons[6]);
  }
  std::vector<std::optional<Grasp>> grasps(B);
  for (int64_t b = 0; b < B; ++b) {
    if (!ok[b]) continue;
    Grasp g{kind, std::move(result[b]), energy[b].item<float>()};
    float closure = 1;
    if (!hit_normals[b].empty())
      closure = torch::stack(hit_normals[b]).sum(0).norm().item<float>() / static_cast<float>(hit_normals[b].size());
    g.closure = closure;
    grasps[b] = std::move(g);
  }
  return grasps;
}

}  // namespace hoi::synth::detail

#include "hoi/tokenizer/search.h"

#include <torch/torch.h>

#include <chrono>

#include "hoi/core/error.h"
#include "hoi/core/stopwatch.h"
#include "hoi/data/frame_pose.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/objects/object.h"

namespace hoi::tokenizer {

using data::split_frames;
using hand::HandSubset;
namespace {

namespace L = data::layout;
using Clock = std::chrono::steady_clock;

// Hand keypoints [N, 42, 3], (with_object) the object's surface points [N, P', 3] and (with_volume)
// the hands' interpenetration volume estimate per hand-frame [N, 2] (cm³), of world frames
// [N, 208]; `stride` picks the surface points used.
struct Points {
  torch::Tensor keypoints, object, volume;
};

// Seconds spent posing (the hands' keypoints and vertices, the object's surface points) and on
// the interpenetration volume (the SDF queries), summed over the calls given it.
struct MeasureTime {
  double pose = 0, volume = 0;
};

// `reach` (m): a hand-frame none of whose keypoints is this close to the object's surface cannot
// touch it (the signed distance changes no faster than the point moves, and every vertex lies
// within `reach` of a keypoint), so only the keypoints are queried for it (0 or less queries every
// hand-frame's vertices).
Points frame_points(const torch::Tensor& frames, const objects::Object& object, const HandSubset hands[2],
                    const torch::Tensor& stride, bool with_object, bool with_volume = false, double reach = 0,
                    MeasureTime* time = nullptr) {
  auto tick = Clock::now();
  auto p = split_frames(frames);
  Points out;
  auto posed = hand::pose_both_hands(hands, p.hand_rot, p.hand_trans);
  out.keypoints = posed.keypoints;
  if (with_object) out.object = object.posed_points(p.angle, p.rot, p.trans).points.index_select(1, stride);
  if (time) {
    time->pose += seconds_since(tick);
    tick = Clock::now();
  }
  if (with_volume) {
    const int64_t N = frames.size(0), K = posed.vertices.size(1) / 2;
    auto verts = posed.vertices.view({N * 2, K, 3});  // hand-frames: frame-major, left then right
    auto rows = torch::arange(N * 2, torch::kLong);
    if (reach > 0) {
      auto dist = object.sdf_values(posed.keypoints, p.angle, p.rot, p.trans).view({N, 2, -1}).amin(2).view({N * 2});
      rows = (dist < reach).nonzero().view({-1});
    }
    out.volume = torch::zeros({N * 2}, frames.options());
    if (rows.numel() > 0) {
      auto f = rows.div(2, "floor");
      auto depth = (-object.sdf_values(verts.index_select(0, rows), p.angle.index_select(0, f),
                                       p.rot.index_select(0, f), p.trans.index_select(0, f)))
                       .clamp_min(0);
      out.volume.index_copy_(0, rows, depth.sum(1) * (hands[0].vertex_area_m2 * 1e6));  // m * m² -> cm³
    }
    out.volume = out.volume.view({N, 2});
  }
  if (time) time->volume += seconds_since(tick);
  return out;
}

// The farthest a subset vertex lies from its nearest keypoint at rest, with 1 cm to spare for the
// skinning's stretch: a hand whose keypoints are all farther than this outside the object has no
// vertex inside it.
double touch_reach(const HandSubset hands[2]) {
  double hand = 0;
  for (int s = 0; s < 2; ++s) {
    auto kp = torch::cat({hands[s].rest_joints, hands[s].rest_tips}, 0);
    hand = std::max(hand, torch::cdist(hands[s].rest_vertices, kp).amin(1).max().item<double>());
  }
  return hand + 0.01;
}

// Per-frame parts of the objective for decoded normalised features `out` [B, T', 208] against the
// truth's frames [f0, f0 + T'): the hand keypoint error (mm, mean over both hands' keypoints), the
// object's surface-point error (mm, times object_weight; with_object) and the hands' mean
// interpenetration volume estimate (cm³ per hand-frame; with_volume). [B, T'] each; the objective
// is their mean over the sequence's frames.
struct Errors {
  torch::Tensor hand, obj, volume;  // obj and volume undefined when not asked for
};

Errors measure(HoiVqVaeImpl& model, const torch::Tensor& out, const Points& gt, int64_t f0, const torch::Tensor& stride,
               const objects::Object& object, const HandSubset hands[2], bool with_object, double object_weight,
               bool with_volume, double reach, MeasureTime* time = nullptr) {
  const int64_t B = out.size(0), T = out.size(1);
  auto pr = frame_points(model.denormalize(out).reshape({B * T, -1}), object, hands, stride, with_object, with_volume,
                         reach, time);
  Errors e;
  e.hand = (pr.keypoints.view({B, T, -1, 3}) - gt.keypoints.narrow(0, f0, T).unsqueeze(0)).norm(2, 3).mean(2) * 1000.0;
  if (with_object)
    e.obj = (pr.object.view({B, T, -1, 3}) - gt.object.narrow(0, f0, T).unsqueeze(0)).norm(2, 3).mean(2) *
            (1000.0 * object_weight);
  if (with_volume) e.volume = pr.volume.view({B, T, 2}).mean(2);
  return e;
}

}  // namespace

torch::Tensor search_codes(HoiVqVaeImpl& model, const torch::Tensor& x, const torch::Tensor& points,
                           const torch::Tensor& truth, const objects::Object& object, const HandSubset hands[2],
                           const SearchOptions& o, SearchReport* report) {
  check(x.dim() == 3 && x.size(0) == 1, "search_codes: expects one sequence [1, T, 208], got " + c10::str(x.sizes()));
  check(truth.dim() == 2 && truth.size(0) == x.size(1) && truth.size(1) == L::kFrameDim,
        "search_codes: truth frames " + c10::str(truth.sizes()) + " do not match the input " + c10::str(x.sizes()));
  check(o.sweeps >= 0 && o.candidates > 0 && o.penetration_weight >= 0,
        "search_codes: sweeps and penetration_weight must be >= 0 and candidates > 0");
  const bool with_volume = o.penetration_weight > 0;
  const double reach = with_volume ? touch_reach(hands) : 0.0;
  torch::NoGradGuard ng;
  auto z = model.encoder_latents(x, points);
  const int S = model.num_streams();
  const int64_t W = z[0].size(2);
  // Candidates per stream: the codes nearest the encoder's latent, nearest first [W, K].
  std::vector<torch::Tensor> cand(S);
  torch::Tensor codes = torch::empty({W, S}, torch::kLong);
  for (int s = 0; s < S; ++s) {
    const auto& book = model.codebook(model.stream_codebook(s))->codebook();
    auto d = torch::cdist(z[s][0].transpose(0, 1), book);  // [W, N]
    cand[s] = std::get<1>(d.topk(std::min<int64_t>(o.candidates, book.size(0)), 1, /*largest=*/false));
    codes.select(1, s).copy_(cand[s].select(1, 0));
  }
  const int64_t P = object.points().size(0);
  const auto stride = torch::arange(0, P, std::max<int64_t>(1, P / 128), torch::kLong);
  const auto gt = frame_points(truth.to(torch::kFloat), object, hands, stride, true);
  const bool decomposed = model.config().variant == Variant::decomposed;
  const int64_t T = x.size(1), fpc = model.config().frames_per_code();
  const double pw = o.penetration_weight;
  // The objective of decoded features [1, T, 208] over the whole sequence.
  auto objective = [&](const torch::Tensor& dec, Errors* parts) {
    auto e = measure(model, dec, gt, 0, stride, object, hands, true, o.object_weight, with_volume, reach);
    if (parts) *parts = e;
    return e.hand.mean().item<double>() + e.obj.mean().item<double>() +
           (with_volume ? pw * e.volume.mean().item<double>() : 0.0);
  };
  auto out = model.decode(codes.unsqueeze(0), points);
  // The current decode's per-frame parts [T]; a swap is judged on the frames it can change.
  Errors cur;
  const double before = objective(out, &cur);
  for (auto* part : {&cur.hand, &cur.obj, &cur.volume})
    if (part->defined()) *part = part->squeeze(0).clone();
  auto object_block = [&](const torch::Tensor& o3) { return o3.narrow(2, L::kObject, L::kObjectDim).contiguous(); };
  torch::Tensor motion = decomposed ? object_block(out) : torch::Tensor();
  if (report) {
    report->error_before_mm = before;
    report->volume_before_cm3 = with_volume ? cur.volume.mean().item<double>() : 0.0;
  }
  int swaps = 0;
  int64_t decodes = 0, decoded_frames = 0;
  double decode_s = 0, measure_s = 0;
  MeasureTime parts_time;
  // The object stream first: the hand decoder reads the decoded object motion.
  std::vector<int> order;
  if (S == 3)
    order = {2, 0, 1};
  else
    for (int s = 0; s < S; ++s) order.push_back(s);
  for (int sweep = 0; sweep < o.sweeps; ++sweep) {
    int swaps_this = 0;
    for (int s : order) {
      // A hand token leaves the object as decoded; an object (or joint) token moves both.
      const bool hand_only = decomposed && s != 2;
      const int64_t spread = o.local ? model.token_reach_frames(s) : -1;
      for (int64_t t = 0; t < W; ++t) {
        auto c = cand[s][t];
        const int64_t K = c.size(0);
        auto batch = codes.unsqueeze(0).repeat({K, 1, 1});
        batch.select(1, t).select(1, s).copy_(c);
        auto tick = Clock::now();
        auto dec = model.decode(batch, points.expand({K, -1, -1}), {},
                                hand_only ? motion.expand({K, -1, -1}) : torch::Tensor());
        decode_s += seconds_since(tick);
        ++decodes;
        decoded_frames += K * dec.size(1);
        // Only the frames the token reaches can differ between the candidates and the current codes.
        const int64_t f0 = spread < 0 ? 0 : std::max<int64_t>(0, t * fpc - spread);
        const int64_t f1 = spread < 0 ? T : std::min<int64_t>(T, (t + 1) * fpc + spread);
        const bool with_object = !hand_only;
        tick = Clock::now();
        auto e = measure(model, dec.narrow(1, f0, f1 - f0), gt, f0, stride, object, hands, with_object, o.object_weight,
                         with_volume, reach, &parts_time);
        auto total = e.hand.sum(1);
        double now = cur.hand.narrow(0, f0, f1 - f0).sum().item<double>();
        if (with_object) {
          total = total + e.obj.sum(1);
          now += cur.obj.narrow(0, f0, f1 - f0).sum().item<double>();
        }
        if (with_volume) {
          total = total + pw * e.volume.sum(1);
          now += pw * cur.volume.narrow(0, f0, f1 - f0).sum().item<double>();
        }
        const int64_t i = total.argmin().item<int64_t>();
        measure_s += seconds_since(tick);
        if ((total[i].item<double>() - now) / static_cast<double>(T) < -1e-6 &&
            c[i].item<int64_t>() != codes[t][s].item<int64_t>()) {
          codes[t][s] = c[i];
          cur.hand.narrow(0, f0, f1 - f0).copy_(e.hand[i]);
          if (with_object) cur.obj.narrow(0, f0, f1 - f0).copy_(e.obj[i]);
          if (with_volume) cur.volume.narrow(0, f0, f1 - f0).copy_(e.volume[i]);
          if (!hand_only && decomposed) motion = object_block(dec.narrow(0, i, 1));
          ++swaps_this;
        }
      }
    }
    swaps += swaps_this;
    if (swaps_this == 0) break;
  }
  if (report) {
    // Measured afresh on the final codes' decode, so the report is exact.
    Errors fin;
    report->error_after_mm = objective(model.decode(codes.unsqueeze(0), points), &fin);
    report->volume_after_cm3 = with_volume ? fin.volume.mean().item<double>() : 0.0;
    report->swaps = swaps;
    report->decodes = decodes;
    report->decoded_frames = decoded_frames;
    report->decode_seconds = decode_s;
    report->measure_seconds = measure_s;
    report->pose_seconds = parts_time.pose;
    report->volume_seconds = parts_time.volume;
  }
  return codes;
}

}  // namespace hoi::tokenizer

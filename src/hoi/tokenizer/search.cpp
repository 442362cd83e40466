#include "hoi/tokenizer/search.h"

#include <torch/torch.h>

#include <algorithm>
#include <chrono>

#include "hoi/core/error.h"
#include "hoi/core/stopwatch.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/geometry/rotation.h"
#include "hoi/objects/object.h"

namespace hoi::tokenizer {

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

// Which keypoint stands for each subset vertex of a hand in the volume's culling: a vertex lies
// at most `bound` from its anchor keypoint (its rest distance, with 1 cm to spare for the
// skinning's stretch), so when the anchor's signed distance exceeds the bound the vertex is
// outside the object (the signed distance changes no faster than the point moves) and is not
// queried.
struct VertexBounds {
  std::vector<int> anchor[2];
  std::vector<float> bound[2];
  double reach = 0;  // the largest bound: a hand-frame whose keypoints are all farther cannot touch
};

VertexBounds vertex_bounds(const HandSubset hands[2]) {
  VertexBounds b;
  for (int s = 0; s < 2; ++s) {
    auto kp = torch::cat({hands[s].rest_joints, hands[s].rest_tips}, 0);
    auto d = torch::cdist(hands[s].rest_vertices, kp);  // [K, 21]
    const auto [dist, idx] = d.min(1);
    const auto dc = dist.to(torch::kFloat).contiguous(), ic = idx.contiguous();
    const float* dv = dc.data_ptr<float>();
    const int64_t* iv = ic.data_ptr<int64_t>();
    for (int64_t v = 0; v < dc.size(0); ++v) {
      b.anchor[s].push_back(static_cast<int>(iv[v]));
      b.bound[s].push_back(dv[v] + 0.01f);
      b.reach = std::max(b.reach, static_cast<double>(b.bound[s].back()));
    }
  }
  return b;
}

// Posing without autograd (hand::pose_skeleton_values, Object::posed_points_values); the volume
// queries only the vertices `bounds` cannot rule out (all of them without bounds).
Points frame_points(const torch::Tensor& frames, const objects::Object& object, const HandSubset hands[2],
                    const torch::Tensor& stride, bool with_object, bool with_volume = false,
                    const VertexBounds* bounds = nullptr, MeasureTime* time = nullptr) {
  auto tick = Clock::now();
  const auto f = frames.contiguous();
  const int64_t N = f.size(0);
  hand::PosedSkeleton posed[2];
  for (int s = 0; s < 2; ++s) {
    const int64_t o = s == 0 ? L::kLeft : L::kRight;
    posed[s] = hand::pose_skeleton_values(hands[s], f.narrow(1, o, L::kHandTrans).reshape({N, L::kJoints, 6}),
                                          f.narrow(1, o + L::kHandTrans, 3));
  }
  Points out;
  out.keypoints = torch::cat({posed[0].keypoints, posed[1].keypoints}, 1);  // [N, 42, 3]
  const auto angle = f.select(1, L::kObject).contiguous();
  const auto rot = geometry::rot6d_to_matrix(f.narrow(1, L::kObject + 1, 6)).contiguous();
  const auto trans = f.narrow(1, L::kObject + 7, 3).contiguous();
  if (with_object) out.object = object.posed_points_values(stride, angle, rot, trans);
  if (time) {
    time->pose += seconds_since(tick);
    tick = Clock::now();
  }
  if (with_volume) {
    const int64_t K = hands[0].rest_vertices.size(0);
    std::vector<float> kp_sdf;
    if (bounds) {
      // Capped at the reach: a farther keypoint rules out every vertex it stands for all the same.
      auto d = object.sdf_values(out.keypoints, angle, rot, trans, static_cast<float>(bounds->reach));  // [N, 42]
      kp_sdf.assign(d.data_ptr<float>(), d.data_ptr<float>() + d.numel());
    }
    // The vertices to query, posed, and the hand-frame each belongs to.
    std::vector<float> pts;
    std::vector<int64_t> pose, row;
    for (int64_t n = 0; n < N; ++n)
      for (int s = 0; s < 2; ++s) {
        const float* kd = bounds ? kp_sdf.data() + (n * 2 + s) * hand::kNumKeypoints : nullptr;
        if (bounds && *std::min_element(kd, kd + hand::kNumKeypoints) >= static_cast<float>(bounds->reach)) continue;
        const float* A = posed[s].transforms.data_ptr<float>() + n * hand::kNumJoints * 12;
        for (int64_t v = 0; v < K; ++v) {
          if (bounds && kd[bounds->anchor[s][static_cast<size_t>(v)]] > bounds->bound[s][static_cast<size_t>(v)])
            continue;
          float x[3];
          hand::skin_vertex_values(hands[s], v, A, x);
          pts.insert(pts.end(), x, x + 3);
          pose.push_back(n);
          row.push_back(n * 2 + s);
        }
      }
    std::vector<float> vol(static_cast<size_t>(N * 2), 0.f);
    if (!pose.empty()) {
      const auto M = static_cast<int64_t>(pose.size());
      auto d = object.sdf_values_at(torch::from_blob(pts.data(), {M, 3}, torch::kFloat),
                                    torch::from_blob(pose.data(), {M}, torch::kLong), angle, rot, trans,
                                    /*cap=*/0.f);  // only the depth inside counts
      const float* dv = d.data_ptr<float>();
      for (int64_t m = 0; m < M; ++m) vol[static_cast<size_t>(row[static_cast<size_t>(m)])] += std::max(-dv[m], 0.f);
    }
    out.volume = torch::tensor(vol, torch::kFloat).view({N, 2}) * (hands[0].vertex_area_m2 * 1e6);  // m * m² -> cm³
  }
  if (time) time->volume += seconds_since(tick);
  return out;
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
               bool with_volume, const VertexBounds* bounds, MeasureTime* time = nullptr) {
  const int64_t B = out.size(0), T = out.size(1);
  auto pr = frame_points(model.denormalize(out).reshape({B * T, -1}), object, hands, stride, with_object, with_volume,
                         bounds, time);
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
  const VertexBounds bounds = vertex_bounds(hands);
  const VertexBounds* cull = o.cull_vertices ? &bounds : nullptr;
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
    auto e = measure(model, dec, gt, 0, stride, object, hands, true, o.object_weight, with_volume, cull);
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
  // The hand decoder's pass over the current codes, rebuilt after a swap.
  HoiVqVaeImpl::HandTrace trace;
  bool trace_valid = false;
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
        // Only the frames the token reaches can differ between the candidates and the current codes.
        const int64_t f0 = spread < 0 ? 0 : std::max<int64_t>(0, t * fpc - spread);
        const int64_t f1 = spread < 0 ? T : std::min<int64_t>(T, (t + 1) * fpc + spread);
        auto tick = Clock::now();
        torch::Tensor dec;  // the candidates' frames [f0, f1)
        if (hand_only && spread >= 0) {
          // The hand decoder on the token's cone, from the trace of the current codes.
          if (!trace_valid) {
            trace = model.hand_trace(codes.unsqueeze(0), points, motion);
            trace_valid = true;
          }
          int64_t c0 = 0, c1 = 0;
          dec = model.decode_hand_candidates(trace, s, t, c, &c0, &c1);
          if (c0 != f0 || c1 != f1)
            throw Error("search_codes: the hand decoder's cone [" + std::to_string(c0) + ", " + std::to_string(c1) +
                        ") is not the token's reach [" + std::to_string(f0) + ", " + std::to_string(f1) + ")");
        } else {
          auto batch = codes.unsqueeze(0).repeat({K, 1, 1});
          batch.select(1, t).select(1, s).copy_(c);
          dec = model.decode(batch, points, {}, hand_only ? motion : torch::Tensor()).narrow(1, f0, f1 - f0);
        }
        decode_s += seconds_since(tick);
        ++decodes;
        decoded_frames += K * dec.size(1);
        const bool with_object = !hand_only;
        tick = Clock::now();
        auto e = measure(model, dec, gt, f0, stride, object, hands, with_object, o.object_weight, with_volume, cull,
                         &parts_time);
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
          trace_valid = false;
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

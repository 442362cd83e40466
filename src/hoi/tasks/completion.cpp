#include "hoi/tasks/completion.h"

#include <torch/torch.h>

#include <cmath>
#include <filesystem>
#include <map>

#include "hoi/core/error.h"
#include "hoi/core/progress.h"
#include "hoi/eval/metrics.h"
#include "hoi/geometry/rotation.h"
#include "hoi/measure/contact.h"
#include "hoi/tasks/corpus.h"
#include "hoi/tasks/outputs.h"

namespace fs = std::filesystem;

namespace hoi::tasks {
namespace {

using hand::Side;
constexpr Side kSides[2] = {Side::kLeft, Side::kRight};
constexpr double kPi = 3.14159265358979323846;

// A sequence's world-frame components (translations relative to its origin, as stored).
struct Parts {
  torch::Tensor rot[2], trans[2];  // [T,16,3,3], [T,3]
  torch::Tensor angle, R, t;       // [T], [T,3,3], [T,3]
};

Parts parts_of(const data::HoiSequence& s) {
  Parts p;
  for (int k = 0; k < 2; ++k) {
    p.rot[k] = s.hand_rotations(kSides[k]).clone();
    p.trans[k] = s.hand_translation(kSides[k]).clone();
  }
  p.angle = s.object_articulation().clone();
  p.R = s.object_rotation().clone();
  p.t = s.object_translation().clone();
  return p;
}

data::HoiSequence sequence_of(const Parts& p, const data::HoiSequence& like) {
  auto s = data::HoiSequence::from_components(p.rot[0], p.trans[0], p.rot[1], p.trans[1], p.angle, p.R, p.t,
                                              like.object, like.fps);
  // The stored translations are already relative to the first-frame object (0 there), so
  // from_components subtracts nothing; the origin is the truth's.
  s.origin = like.origin.defined() ? like.origin.clone() : s.origin;
  return s;
}

// Every per-frame tensor of `p`, for one loop over them. Rotations are flagged.
template <typename F>
void for_each_track(Parts& p, F f) {
  for (int k = 0; k < 2; ++k) {
    f(p.rot[k], true);
    f(p.trans[k], false);
  }
  f(p.angle, false);
  f(p.R, true);
  f(p.t, false);
}

}  // namespace

FrameSpan produced_frames(Task task, int64_t n, int64_t fpc) {
  check(fpc >= 1, "frames per code must be at least 1");
  const int64_t W = (n + fpc - 1) / fpc;
  check(W >= 3, "a sequence of " + std::to_string(n) + " frames has " + std::to_string(W) +
                    " windows; the completion tasks need at least 3");
  switch (task) {
    case Task::kPredict: return {prediction_windows(W) * fpc, n};
    case Task::kInterpolate: {
      const auto [h, e] = interpolation_windows(W);
      return {h * fpc, std::min(e * fpc, n)};
    }
    case Task::kHandGen: return {0, n};
    default: break;
  }
  throw Error("the task must be predict, interpolate or handgen to have produced frames, not " + task_name(task));
}

data::HoiSequence complete_baseline(const data::HoiSequence& truth, Task task, const std::string& kind, int64_t fpc) {
  const bool ok = (task == Task::kPredict && (kind == "hold" || kind == "velocity")) ||
                  (task == Task::kInterpolate && kind == "linear");
  check(ok, "baseline '" + kind + "' does not answer " + task_name(task) +
                " (prediction: hold or velocity; interpolation: linear)");
  const int64_t n = truth.n_frames();
  const auto span = produced_frames(task, n, fpc);
  Parts p = parts_of(truth);
  const int64_t last = span.begin - 1;  // the last given frame before the produced ones
  const int64_t len = span.end - span.begin;
  if (len <= 0) return sequence_of(p, truth);
  auto steps = torch::arange(1, len + 1, torch::kFloat32);  // frames after `last`
  if (kind == "hold" || (kind == "velocity" && last < 1)) {
    for_each_track(p, [&](torch::Tensor& x, bool) { x.narrow(0, span.begin, len).copy_(x[last].unsqueeze(0)); });
  } else if (kind == "velocity") {
    for_each_track(p, [&](torch::Tensor& x, bool rotation) {
      const auto a = x[last - 1], b = x[last];
      auto shape = std::vector<int64_t>(b.dim() + 1, 1);
      shape[0] = len;
      if (rotation) {  // the same relative turn every frame: R_b (R_a^T R_b)^k
        const auto step = geometry::matrix_to_axis_angle(torch::matmul(a.transpose(-1, -2), b));  // [...,3]
        auto k_shape = std::vector<int64_t>(step.dim() + 1, 1);
        k_shape[0] = len;
        const auto turns = geometry::axis_angle_to_matrix(step.unsqueeze(0) * steps.view(k_shape));
        x.narrow(0, span.begin, len).copy_(torch::matmul(b.unsqueeze(0), turns));
      } else {
        x.narrow(0, span.begin, len).copy_(b.unsqueeze(0) + (b - a).unsqueeze(0) * steps.view(shape));
      }
    });
  } else {  // linear, toward the first frame after the gap (held when the gap reaches the end)
    const int64_t next = span.end < n ? span.end : last;
    const auto s = steps / static_cast<float>(next - last > 0 ? next - last : 1);
    for_each_track(p, [&](torch::Tensor& x, bool rotation) {
      const auto a = x[last], b = x[next];
      auto shape = std::vector<int64_t>(b.dim() + 1, 1);
      shape[0] = len;
      if (rotation) {
        const auto n_rot = b.numel() / 9;
        auto a9 = a.reshape({1, n_rot, 3, 3}).expand({len, n_rot, 3, 3});
        auto b9 = b.reshape({1, n_rot, 3, 3}).expand({len, n_rot, 3, 3});
        auto t = s.view({len, 1}).expand({len, n_rot});
        x.narrow(0, span.begin, len)
            .copy_(geometry::matrix_slerp(a9, b9, t).reshape(x.narrow(0, span.begin, len).sizes()));
      } else {
        x.narrow(0, span.begin, len).copy_(a.unsqueeze(0) + (b - a).unsqueeze(0) * s.view(shape));
      }
    });
  }
  return sequence_of(p, truth);
}

void write_completion_baseline(const data::Dataset& ds, Task task, const std::string& kind, const std::string& out,
                               const std::string& split, int64_t fpc) {
  check(!fs::exists(fs::path(out) / "manifest.jsonl"), out + " already holds a dataset; choose a new --out");
  const auto infos = ds.split(split);
  check(!infos.empty(), "dataset '" + ds.dir() + "' has no sequences in split '" + split + "'");
  std::vector<std::pair<data::SequenceInfo, data::HoiSequence>> seqs;
  Progress progress("baseline " + kind, static_cast<int64_t>(infos.size()), "sequences");
  for (const auto& info : infos) {
    auto gi = info;
    gi.extra["source"] = "baseline:" + kind;
    seqs.emplace_back(gi, complete_baseline(ds.load(info.id), task, kind, fpc));
    progress.advance(1);
  }
  write_sequences(out, seqs, ds.dir());
}

nlohmann::json evaluate_completion(const data::Dataset& real, const data::Dataset& generated, Task task,
                                   const hand::HandModel& left, const hand::HandModel& right, const std::string& split,
                                   int64_t fpc) {
  torch::NoGradGuard no_grad;
  std::map<std::string, const data::SequenceInfo*> by_id;
  const auto infos = real.split(split);
  for (const auto& i : infos) by_id[i.id] = &i;
  std::vector<double> ade, fde, obj_t, obj_r;
  int64_t frames = 0;
  std::map<std::string, int> answered;
  const auto gen_infos = generated.split(split);
  check(!gen_infos.empty(), "generated dataset '" + generated.dir() + "' has no sequences in split '" + split + "'");
  Progress progress("eval complete " + task_name(task), static_cast<int64_t>(gen_infos.size()), "sequences");
  for (const auto& g : gen_infos) {
    const std::string base = g.id.substr(0, g.id.find("__"));
    auto it = by_id.find(base);
    check(it != by_id.end(), "generated sequence '" + g.id + "' answers no " + split + " sequence of " + real.dir());
    const auto& info = *it->second;
    check(g.n_frames == info.n_frames, "generated sequence '" + g.id + "' has " + std::to_string(g.n_frames) +
                                           " frames; the real one has " + std::to_string(info.n_frames));
    const auto span = produced_frames(task, info.n_frames, fpc);
    const int64_t len = span.end - span.begin;
    if (len <= 0) continue;
    const auto truth = real.load(info.id), gen = generated.load(g.id);
    const auto pt = measure::pose_sequence(truth, left, right), pg = measure::pose_sequence(gen, left, right);
    auto kp = [&](const measure::PosedSequence& p) {  // [len, 42, 3]
      return torch::cat({p.keypoints[0], p.keypoints[1]}, 1).narrow(0, span.begin, len);
    };
    const auto r = eval::ade_fde(kp(pg).unsqueeze(0), kp(pt).unsqueeze(0));
    ade.push_back(r.ade * 1000.0);
    fde.push_back(r.fde * 1000.0);
    if (task != Task::kHandGen) {
      obj_t.push_back((gen.object_translation() - truth.object_translation())
                          .narrow(0, span.begin, len)
                          .norm(2, -1)
                          .mean()
                          .item<double>() *
                      1000.0);
      const auto d =
          torch::matmul(gen.object_rotation().transpose(-1, -2), truth.object_rotation()).narrow(0, span.begin, len);
      const auto cosine = ((d.diagonal(0, -2, -1).sum(-1) - 1) / 2).clamp(-1, 1);
      obj_r.push_back(torch::acos(cosine).mean().item<double>() * 180.0 / kPi);
    }
    frames += len;
    ++answered[base];
    progress.advance(1);
  }
  auto interval = [](const std::vector<double>& v) -> nlohmann::json {
    if (v.size() < 2) return {{"mean", v.empty() ? 0.0 : v[0]}, {"ci95", 0.0}};
    const auto ci = eval::mean_ci95(v);
    return {{"mean", ci.mean}, {"ci95", ci.half_width}};
  };
  nlohmann::json j{{"task", task_name(task)}, {"sequences", answered.size()}, {"generations", ade.size()},
                   {"frames", frames},        {"ade_mm", interval(ade)},      {"fde_mm", interval(fde)}};
  if (task != Task::kHandGen) {
    j["object_translation_mm"] = interval(obj_t);
    j["object_rotation_deg"] = interval(obj_r);
  }
  return j;
}

}  // namespace hoi::tasks

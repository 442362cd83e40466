#include "hoi/tokenizer/trainer.h"

#include <torch/torch.h>

#include <chrono>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <iostream>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/core/parallel.h"
#include "hoi/core/progress.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/dist/communicator.h"
#include "hoi/geometry/rotation.h"
#include "hoi/hand/hand_model.h"
#include "hoi/io/module_tensors.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/library.h"
#include "hoi/tokenizer/tokenizer.h"
#include "hoi/train/rank_seed.h"
#include "hoi/train/run.h"

namespace hoi::tokenizer {

namespace fs = std::filesystem;
namespace L = data::layout;

int64_t SplitData::total_frames() const {
  int64_t n = 0;
  for (const auto& f : frames) n += f.size(0);
  return n;
}

SplitData load_split(const data::Dataset& dataset, const std::string& split, const objects::ObjectLibrary& library,
                     int workers) {
  auto infos = dataset.split(split);
  if (infos.empty())
    throw Error("tokenizer: dataset '" + dataset.dir() + "' has no '" + split +
                "' sequences (make one with `hoigpt data synth --out DIR`)");
  SplitData d;
  d.frames.resize(infos.size());
  std::map<std::string, int> index;
  for (const auto& info : infos) {
    if (!index.count(info.object)) {
      index[info.object] = static_cast<int>(d.object_names.size());
      d.object_names.push_back(info.object);
      d.objects.push_back(library.get(info.object));
    }
    d.object_index.push_back(index[info.object]);
  }
  d.by_object.resize(d.object_names.size());
  for (size_t i = 0; i < d.object_index.size(); ++i) d.by_object[static_cast<size_t>(d.object_index[i])].push_back(i);
  parallel_for_each(infos.size(), default_workers(workers),
                    [&](size_t i) { d.frames[i] = dataset.load(infos[i].id).frames.contiguous(); });
  return d;
}

std::pair<torch::Tensor, torch::Tensor> feature_statistics(const SplitData& data, const HoiVqVae& model,
                                                           double min_std) {
  torch::NoGradGuard ng;
  auto sum = torch::zeros({L::kFrameDim}, torch::kFloat64), sq = torch::zeros({L::kFrameDim}, torch::kFloat64);
  double n = 0;
  for (const auto& f : data.frames) {
    auto d = model->to_feature_space(f).to(torch::kFloat64);
    sum += d.sum(0);
    sq += d.pow(2).sum(0);
    n += static_cast<double>(f.size(0));
  }
  auto mean = sum / n;
  auto var = (sq / n - mean.pow(2)).clamp_min(0);
  return {mean.to(torch::kFloat32), var.sqrt().clamp_min(min_std).to(torch::kFloat32)};
}

namespace {
// One of `candidates` (sequence indices into `data`), uniformly or by length.
size_t draw_sequence(const SplitData& data, const std::vector<size_t>& candidates, bool by_length,
                     std::mt19937_64& rng) {
  if (!by_length) return candidates[std::uniform_int_distribution<size_t>(0, candidates.size() - 1)(rng)];
  int64_t total = 0;
  for (size_t c : candidates) total += data.frames[c].size(0);
  int64_t u = std::uniform_int_distribution<int64_t>(0, total - 1)(rng);
  for (size_t c : candidates) {
    u -= data.frames[c].size(0);
    if (u < 0) return c;
  }
  return candidates.back();
}
}  // namespace

Batch sample_batch(const SplitData& data, int batch, int window, std::mt19937_64& rng, int groups, bool by_length) {
  std::vector<torch::Tensor> windows;
  Batch b;
  const int per_group = groups > 0 ? (batch + groups - 1) / groups : 1;
  std::vector<size_t> all;
  if (by_length) {
    all.resize(data.size());
    for (size_t i = 0; i < all.size(); ++i) all[i] = i;
  }
  size_t s = 0;
  for (int i = 0; i < batch; ++i) {
    if (i % per_group == 0) {
      s = by_length ? draw_sequence(data, all, true, rng)
                    : std::uniform_int_distribution<size_t>(0, data.size() - 1)(rng);
    } else {
      s = draw_sequence(data, data.by_object[static_cast<size_t>(data.object_index[s])], by_length, rng);
    }
    const auto& f = data.frames[s];
    const int64_t T = f.size(0);
    torch::Tensor w;
    if (T >= window) {
      const int64_t start = std::uniform_int_distribution<int64_t>(0, T - window)(rng);
      w = f.narrow(0, start, window);
    } else {
      w = torch::cat({f, f.narrow(0, T - 1, 1).expand({window - T, f.size(1)})}, 0);
    }
    windows.push_back(w);
    b.object_index.push_back(data.object_index[s]);
  }
  b.frames = torch::stack(windows, 0);
  return b;
}

torch::Tensor object_point_table(const std::vector<std::shared_ptr<const objects::Object>>& objects, int n) {
  std::vector<torch::Tensor> pts;
  for (const auto& o : objects) pts.push_back(subsample_points(o->points(), n));
  return torch::stack(pts, 0);
}

torch::Tensor batch_points(const torch::Tensor& table, const Batch& b) {
  return table.index_select(0, torch::tensor(b.object_index, torch::kLong));
}

void optimizer_step(HoiVqVae& model, AdamW& adam, const torch::Tensor& loss, double clip, double lr,
                    double weight_decay, dist::Communicator* comm) {
  model->zero_grad();
  loss.backward();
  if (comm != nullptr) dist::sum_gradients(*comm, *model);
  if (clip > 0) torch::nn::utils::clip_grad_norm_(model->parameters(), clip);
  adam.step(lr, weight_decay);
}

namespace {
constexpr uint64_t kStepSalt = 17;  // train::step_seed's salt of the tokenizer's batches
}  // namespace

StepResult training_step(HoiVqVae& model, AdamW& adam, LossComputer& losses, const TokenizerConfig& cfg,
                         const SplitData& train, const torch::Tensor& points, int64_t step, dist::Communicator* comm) {
  const uint64_t seed = train::step_seed(cfg.train.seed, step, kStepSalt);
  torch::manual_seed(seed);
  std::mt19937_64 rng(seed);
  auto batch = sample_batch(train, cfg.train.batch, cfg.train.window, rng, cfg.train.objects_per_batch,
                            cfg.train.sampling == "frame");
  const bool several = comm != nullptr && comm->world_size() > 1;
  double share = 1;  // this rank's part of the whole batch
  if (several) {
    const auto mine = dist::shard(cfg.train.batch, *comm);
    batch.frames = batch.frames.narrow(0, mine.begin, mine.size());
    const auto& all = batch.object_index;
    batch.object_index = std::vector<int>(all.begin() + mine.begin, all.begin() + mine.end);
    share = static_cast<double>(mine.size()) / cfg.train.batch;
    train::seed_rank_draws(seed, *comm);
  }
  StepResult r;
  auto loss = losses.compute(model, batch, batch_points(points, batch), true, r.stats, geometry_scale(cfg, step));
  if (several) {
    // The batch means of every term add up over the ranks weighted by their shares.
    loss = loss * share;
    auto v = dist::sum(*comm, {r.stats.loss * share, r.stats.recon * share, r.stats.velocity * share,
                               r.stats.commit * share, r.stats.penetration * share, r.stats.contact * share,
                               r.stats.region * share, r.stats.keypoint * share});
    r.stats.loss = v[0], r.stats.recon = v[1], r.stats.velocity = v[2], r.stats.commit = v[3];
    r.stats.penetration = v[4], r.stats.contact = v[5], r.stats.region = v[6], r.stats.keypoint = v[7];
  }
  const auto& st = r.stats;
  train::check_loss_terms("tokenizer train", step + 1,
                          {{"recon", st.recon},
                           {"velocity", st.velocity},
                           {"commit", st.commit},
                           {"penetration", st.penetration},
                           {"contact", st.contact},
                           {"region", st.region},
                           {"keypoint", st.keypoint},
                           {"loss", st.loss}});
  r.lr = warmup_cosine_lr(cfg.train.lr, cfg.train.warmup, cfg.train.steps, cfg.train.min_lr_ratio, step);
  optimizer_step(model, adam, loss, cfg.train.clip, r.lr, cfg.train.weight_decay, comm);
  return r;
}

// ---- losses ---------------------------------------------------------------------------------

torch::Tensor feature_weights(const LossConfig& l) {
  auto w = torch::ones({L::kFrameDim});
  for (int off : {L::kLeft, L::kRight}) {
    w.narrow(0, off, 6).fill_(l.wrist_weight > 0 ? l.wrist_weight : l.root_weight);  // wrist (global) rotation
    w.narrow(0, off + L::kHandTrans, 3).fill_(l.translation_weight);
  }
  w.narrow(0, L::kObject, 7).fill_(l.root_weight);  // articulation and rotation
  if (l.articulation_weight > 0) w.narrow(0, L::kObject, 1).fill_(l.articulation_weight);
  w.narrow(0, L::kObject + 7, 3).fill_(l.translation_weight);
  return w / w.mean();
}

LossComputer::LossComputer(const TokenizerConfig& config, std::vector<std::shared_ptr<const objects::Object>> objects)
    : config_(config), weights_(feature_weights(config.loss)), objects_(std::move(objects)) {
  for (int s = 0; s < 2; ++s) {
    auto model = hand::load_chosen_hand(static_cast<hand::Side>(s));
    hands_[s] = make_hand_subset(*model, config.loss.geo_vertices);
  }
}

namespace {
// Per-element reconstruction error, loss.recon "l1" or "smooth_l1".
torch::Tensor recon_error(const std::string& kind, const torch::Tensor& a, const torch::Tensor& b) {
  if (kind == "l2") return torch::mse_loss(a, b, at::Reduction::None);
  return kind == "l1" ? torch::l1_loss(a, b, at::Reduction::None) : torch::smooth_l1_loss(a, b, at::Reduction::None);
}
// ... with the articulation column's error by its own kind where loss.articulation_recon names one.
torch::Tensor frame_error(const LossConfig& l, const torch::Tensor& a, const torch::Tensor& b) {
  auto e = recon_error(l.recon, a, b);
  if (l.articulation_recon.empty() || l.articulation_recon == l.recon) return e;
  auto art = recon_error(l.articulation_recon, a.narrow(-1, L::kObject, 1), b.narrow(-1, L::kObject, 1));
  return torch::cat({e.narrow(-1, 0, L::kObject), art, e.narrow(-1, L::kObject + 1, L::kObjectDim - 1)}, -1);
}
}  // namespace

double geometry_scale(const TokenizerConfig& c, int64_t step) {
  const double p = static_cast<double>(step) / std::max(1, c.train.steps);
  if (p < c.loss.geo_start) return 0.0;
  return c.loss.geo_ramp <= 0 ? 1.0 : std::min(1.0, (p - c.loss.geo_start) / c.loss.geo_ramp);
}

torch::Tensor LossComputer::compute(HoiVqVae& model, const Batch& batch, const torch::Tensor& points, bool train,
                                    StepStats& st, double geo_scale) {
  const auto& lc = config_.loss;
  auto x = model->normalize(batch.frames);
  auto out = model->forward(x, points, train ? lc.mask_prob : 0.0);
  auto rec_loss = [&](const torch::Tensor& a, const torch::Tensor& b) {
    return (frame_error(lc, a, b) * weights_).mean();
  };
  auto recon = rec_loss(out.recon, x);
  auto vel = rec_loss(out.recon.narrow(1, 1, x.size(1) - 1) - out.recon.narrow(1, 0, x.size(1) - 1),
                      x.narrow(1, 1, x.size(1) - 1) - x.narrow(1, 0, x.size(1) - 1));
  torch::Tensor loss = recon + lc.recon_velocity * vel + lc.commit * out.commit;
  st.recon = recon.item<double>();
  st.velocity = vel.item<double>();
  st.commit = out.commit.item<double>();
  for (int i = 0; i < 2; ++i) st.perplexity[i] = out.perplexity[i].defined() ? out.perplexity[i].item<double>() : 0;
  st.penetration = st.contact = st.region = st.keypoint = 0;
  const bool with_geometry = geo_scale > 0 && (lc.penetration > 0 || lc.contact > 0 || lc.region > 0);
  if (with_geometry || lc.keypoint > 0) {
    // Decoded and true frames in world units, every geo_frame_stride-th frame.
    const int64_t stride = std::max(1, lc.geo_frame_stride);
    auto idx = torch::arange(0, x.size(1), stride, torch::kLong);
    auto pred = model->denormalize(out.recon).index_select(1, idx);
    auto gt = batch.frames.index_select(1, idx);
    std::map<int, std::vector<int64_t>> groups;
    for (size_t i = 0; i < batch.object_index.size(); ++i)
      groups[batch.object_index[i]].push_back(static_cast<int64_t>(i));
    torch::Tensor pen = torch::zeros({}), con = torch::zeros({}), reg = torch::zeros({}), kp = torch::zeros({});
    const double B = static_cast<double>(batch.object_index.size());
    for (const auto& [obj_index, items] : groups) {
      auto sel = torch::tensor(items, torch::kLong);
      auto pf = pred.index_select(0, sel).reshape({-1, L::kFrameDim});
      torch::Tensor gf;
      {
        torch::NoGradGuard ng;
        gf = gt.index_select(0, sel).reshape({-1, L::kFrameDim});
      }
      const FramePose pp = split_frames(pf);
      FramePose gp;
      HandPoints gh;
      {
        torch::NoGradGuard ng;
        gp = split_frames(gf);
        gh = hand::pose_both_hands(hands_, gp.hand_rot, gp.hand_trans);
      }
      const auto& object = *objects_.at(obj_index);
      auto ph = hand::pose_both_hands(hands_, pp.hand_rot, pp.hand_trans);
      const double w = static_cast<double>(items.size()) / B;
      if (lc.keypoint > 0) kp = kp + w * keypoint_error_cm(ph.keypoints, gh.keypoints);
      if (!with_geometry) continue;
      // At the decoded object pose, held fixed: the geometric terms move the hands to the object,
      // never the object away from imprecise hands (which, measured, cost object accuracy).
      const auto oa = pp.angle.detach(), orot = pp.rot.detach(), otr = pp.trans.detach();
      SdfFn pred_sdf = [&](const torch::Tensor& q) { return object.sdf(q, oa, orot, otr); };
      SdfFn gt_sdf = [&](const torch::Tensor& q) { return object.sdf(q, gp.angle, gp.rot, gp.trans); };
      auto g = geometry_losses(ph, gh, pred_sdf, gt_sdf, lc.phi_m, lc.tau_m);
      pen = pen + w * g.penetration;
      con = con + w * g.contact;
      reg = reg + w * g.region;
    }
    if (with_geometry) loss = loss + geo_scale * (lc.penetration * pen + lc.contact * con + lc.region * reg);
    if (lc.keypoint > 0) loss = loss + lc.keypoint * kp;
    st.keypoint = kp.item<double>();
    st.penetration = pen.item<double>();
    st.contact = con.item<double>();
    st.region = reg.item<double>();
  }
  st.loss = loss.item<double>();
  st.codes = out.codes;
  return loss;
}

// ---- the training loop ----------------------------------------------------------------------

namespace {

// The training and validation splits, with the validation objects that training never saw given
// their points and SDF too; `points` [objects, P, 3] is the point table of all of them.
struct RunData {
  SplitData train, val;
  std::vector<std::shared_ptr<const objects::Object>> objects;
  torch::Tensor points;
};

RunData load_run_data(const data::Dataset& dataset, const objects::ObjectLibrary& library, int points, int workers) {
  RunData d;
  d.train = load_split(dataset, "train", library, workers);
  d.val = load_split(dataset, dataset.split("val").empty() ? "test" : "val", library, workers);
  d.objects = d.train.objects;
  std::vector<std::string> names = d.train.object_names;
  for (auto& index : d.val.object_index) {
    const auto& n = d.val.object_names[static_cast<size_t>(index)];
    auto it = std::find(names.begin(), names.end(), n);
    index = static_cast<int>(it - names.begin());
    if (it == names.end()) {
      names.push_back(n);
      d.objects.push_back(library.get(n));
    }
  }
  d.points = object_point_table(d.objects, points);
  return d;
}

// The weights a run starts from: a resume's own copy (or, from a train_state that did not carry
// one, model.safetensors of the same step), a fine-tune's folder, or fresh feature statistics.
void start_weights(HoiVqVae& model, train::Run& run, AdamW& adam, const TrainOptions& opt, const SplitData& train,
                   int64_t& start_step) {
  if (run.resuming()) {
    auto saved = run.resume(adam);
    start_step = saved.step;
    if (!saved.weights.empty()) {
      io::load_module_tensors(*model, saved.weights, run.state_path());
      return;
    }
    const auto model_path = (fs::path(opt.out_dir) / "model.safetensors").string();
    auto m = io::load_safetensors(model_path);
    auto it = m.metadata.find("step");
    if (it == m.metadata.end() || it->second != std::to_string(start_step))
      throw Error("tokenizer train --resume: model.safetensors and train_state.safetensors in '" + opt.out_dir +
                  "' are from different steps (a stop during a checkpoint?); the run cannot be resumed exactly");
    io::load_module_tensors(*model, m.tensors, model_path);
  } else if (!opt.init_dir.empty()) {
    const auto path = (fs::path(opt.init_dir) / "model.safetensors").string();
    io::load_module_tensors(*model, io::load_safetensors(path).tensors, path);  // its feature statistics too
  } else {
    auto [mean, std] = feature_statistics(train, model);
    model->set_normalization(mean, std);
  }
}

constexpr double kOpenRad = 0.2;  // an articulation this far from its rest angle counts as open

// The validation line of log.jsonl: reconstruction loss, hand and object translation error (mm)
// and the codes used, over fixed windows.
nlohmann::json validation_line(HoiVqVae& model, const std::vector<Batch>& batches, const torch::Tensor& points,
                               const TokenizerConfig& cfg, int64_t step) {
  model->eval();
  torch::NoGradGuard ng;
  double rec = 0, hand_mm = 0, obj_mm = 0, open_rad = 0;
  int64_t open_frames = 0;
  std::set<int64_t> used[2];
  for (const auto& b : batches) {
    auto x = model->normalize(b.frames);
    auto o = model->forward(x, batch_points(points, b));
    rec += recon_error(cfg.loss.recon, o.recon, x).mean().item<double>();
    auto pred = model->denormalize(o.recon);
    auto translation_mm = [&](int off) {
      return 1000.0 * (pred.narrow(2, off, 3) - b.frames.narrow(2, off, 3)).norm(2, 2).mean().item<double>();
    };
    hand_mm += 0.5 * (translation_mm(L::kLeft + L::kHandTrans) + translation_mm(L::kRight + L::kHandTrans));
    obj_mm += translation_mm(L::kObject + 7);
    // The articulation where it is open (a lid or blade away from its rest angle by 0.2 rad).
    const auto truth = b.frames.select(2, L::kObject), open = truth.gt(kOpenRad);
    open_frames += open.sum().item<int64_t>();
    open_rad += (pred.select(2, L::kObject) - truth).abs().masked_select(open).sum().item<double>();
    for (int s = 0; s < model->num_streams(); ++s) {
      auto c = o.codes.select(2, s).flatten();
      auto acc = c.accessor<int64_t, 1>();
      for (int64_t i = 0; i < c.size(0); ++i) used[model->stream_codebook(s)].insert(acc[i]);
    }
  }
  const double n = static_cast<double>(batches.size());
  nlohmann::json j{{"step", step},
                   {"val_recon", rec / n},
                   {"val_hand_translation_mm", hand_mm / n},
                   {"val_object_translation_mm", obj_mm / n}};
  if (open_frames > 0) j["val_open_articulation_deg"] = open_rad / static_cast<double>(open_frames) * 180.0 / M_PI;
  for (int i = 0; i < model->num_codebooks(); ++i)
    j[i == 0 ? "val_hand_codes_used" : "val_object_codes_used"] = used[i].size();
  model->train();
  return j;
}

// The training losses and code hits of one log interval, and its log line and status text.
class Interval {
 public:
  explicit Interval(HoiVqVae model) : model_(std::move(model)) {
    for (int i = 0; i < model_->num_codebooks(); ++i)
      hits_[i].assign(static_cast<size_t>(model_->codebook(i)->num_codes()), 0);
  }
  void add(const StepStats& st) {
    sum_.loss += st.loss;
    sum_.recon += st.recon;
    sum_.velocity += st.velocity;
    sum_.commit += st.commit;
    sum_.penetration += st.penetration;
    sum_.contact += st.contact;
    sum_.region += st.region;
    sum_.keypoint += st.keypoint;
    sum_.perplexity[0] += st.perplexity[0];
    sum_.perplexity[1] += st.perplexity[1];
    ++n_;
    for (int s = 0; s < model_->num_streams(); ++s) {
      auto c = st.codes.select(2, s).flatten().contiguous();
      auto a = c.accessor<int64_t, 1>();
      auto& h = hits_[model_->stream_codebook(s)];
      for (int64_t i = 0; i < c.size(0); ++i) ++h[static_cast<size_t>(a[i])];
    }
  }
  double mean_loss() const { return sum_.loss / n_; }
  // The log line and status of the interval ending at `step`; starts the next interval.
  nlohmann::json close(int64_t step, double lr, bool keypoint, std::string& status) {
    const auto now = std::chrono::steady_clock::now();
    const double rate = n_ / std::max(std::chrono::duration<double>(now - since_).count(), 1e-9);
    since_ = now;
    const double n = n_;
    nlohmann::json j{{"step", step},
                     {"lr", lr},
                     {"loss", sum_.loss / n},
                     {"recon", sum_.recon / n},
                     {"velocity", sum_.velocity / n},
                     {"commit", sum_.commit / n},
                     {"penetration", sum_.penetration / n},
                     {"contact", sum_.contact / n},
                     {"region", sum_.region / n},
                     {"steps_per_s", rate},
                     {"usage_hand", usage(0)},
                     {"perplexity_hand", sum_.perplexity[0] / n}};
    if (keypoint) j["keypoint_cm"] = sum_.keypoint / n;
    const bool objects = model_->num_codebooks() > 1;
    if (objects) {
      j["usage_object"] = usage(1);
      j["perplexity_object"] = sum_.perplexity[1] / n;
    }
    std::ostringstream o;
    o.precision(4);
    o << "step " << step << " loss " << sum_.loss / n << " recon " << sum_.recon / n << " commit " << sum_.commit / n
      << " pen " << sum_.penetration / n << " con " << sum_.contact / n << " reg " << sum_.region / n;
    if (keypoint) o << " kp " << sum_.keypoint / n << " cm";
    o << " codes " << static_cast<int>(100 * usage(0)) << "%";
    if (objects) o << "/" << static_cast<int>(100 * usage(1)) << "%";
    o << " " << rate << " steps/s";
    status = o.str();
    sum_ = StepStats{};
    n_ = 0;
    for (auto& h : hits_) std::fill(h.begin(), h.end(), 0);
    return j;
  }

 private:
  double usage(int i) const {
    if (hits_[i].empty()) return 0.0;
    int64_t u = 0;
    for (auto v : hits_[i]) u += v > 0;
    return static_cast<double>(u) / static_cast<double>(hits_[i].size());
  }
  HoiVqVae model_;
  StepStats sum_;
  int n_ = 0;
  std::vector<int64_t> hits_[2];
  std::chrono::steady_clock::time_point since_ = std::chrono::steady_clock::now();
};

}  // namespace

TrainResult train_tokenizer(TokenizerConfig cfg, const TrainOptions& opt) {
  check(!opt.data_dir.empty() && !opt.out_dir.empty(), "tokenizer train: give --data DIR and --out DIR");
  check(!(opt.resume && !opt.init_dir.empty()),
        "tokenizer train: --resume continues the run in --out, --init starts a new one from a model folder; pass one "
        "of them");
  train::Run run("tokenizer train", opt.out_dir, opt.resume, "choose another --out", opt.comm);
  run.hook = opt.on_checkpoint;
  ConvolutionThreads conv_threads;
  auto& comm = run.comm();
  std::ostream& log = run.log_stream(opt.log ? *opt.log : std::cerr);
  cfg.train.batch *= static_cast<int>(comm.world_size());  // the job's batch; a resume reads it from the folder
  objects::ObjectLibrary library(objects::dataset_library_options(opt.data_dir));
  auto dataset =
      data::Dataset::open(opt.data_dir, std::set<std::string>(library.names().begin(), library.names().end()));
  // A fine-tune keeps the sizes of the model it starts from; losses and schedule are this run's.
  // A resume takes the run's own config; only the step count may change.
  if (!opt.init_dir.empty()) cfg.model = load_config(opt.init_dir).model;
  if (opt.resume) {
    const int steps = cfg.train.steps;
    cfg = load_config(opt.out_dir);
    cfg.train.steps = steps;
  }
  check(cfg.train.batch % comm.world_size() == 0,
        "tokenizer train: the run's batch of " + std::to_string(cfg.train.batch) + " does not split evenly over " +
            std::to_string(comm.world_size()) + " processes; use a number of processes that divides it");
  torch::manual_seed(cfg.train.seed);  // initial weights depend on the seed only
  HoiVqVae model(cfg.model);
  for (int i = 0; i < model->num_codebooks(); ++i) model->codebook(i)->set_communicator(opt.comm);

  log << "tokenizer train: loading '" << opt.data_dir << "'\n";
  auto d = load_run_data(dataset, library, cfg.model.points, opt.workers);
  log << "tokenizer train: " << d.train.size() << " training sequences (" << d.train.total_frames() << " frames), "
      << d.val.size() << " validation sequences, " << d.objects.size() << " objects; variant "
      << to_string(cfg.model.variant) << ", preset " << cfg.preset << "\n";
  AdamW adam(*model, kTokenizerAdamW);
  int64_t start_step = 0;
  start_weights(model, run, adam, opt, d.train, start_step);
  if (cfg.train.freeze != "none") {
    check(run.resuming() || !opt.init_dir.empty(),
          "tokenizer train: train.freeze \"" + cfg.train.freeze +
              "\" keeps trained parts fixed; start from a trained folder with --init (or continue with --resume)");
    model->freeze(cfg.train.freeze);
    log << "tokenizer train: keeping "
        << (cfg.train.freeze == "hands" ? "the hand encoder and codebook" : "every encoder and codebook") << " fixed\n";
  }
  run.synchronize(*model, adam);
  if (run.resuming())
    log << "tokenizer train: resuming at step " << start_step << " of " << cfg.train.steps << "\n";
  else if (!opt.init_dir.empty())
    log << "tokenizer train: starting from the weights of '" << opt.init_dir << "'\n";
  LossComputer losses(cfg, d.objects);
  std::mt19937_64 vrng(cfg.train.seed + 424242);  // fixed validation windows
  std::vector<Batch> val_batches;
  for (int n = 0; n < cfg.train.val_windows; n += cfg.train.batch)
    val_batches.push_back(
        sample_batch(d.val, std::min(cfg.train.batch, cfg.train.val_windows - n), cfg.train.window, vrng));

  model->train();
  TrainResult result;
  // Counts this run's steps (so rate and ETA are right after a resume); the status names the step.
  Progress progress("tokenizer train", cfg.train.steps - start_step, "steps", &log);
  Interval interval(model);
  const int64_t last = cfg.train.steps;
  for (int64_t step = start_step; step < last; ++step) {
    const auto [st, lr] = training_step(model, adam, losses, cfg, d.train, d.points, step, &comm);
    interval.add(st);
    const int64_t done = step + 1;
    std::ostringstream status;
    status.precision(4);
    status << "step " << done << " loss " << st.loss << " recon " << st.recon << " pen " << st.penetration << " lr "
           << lr;
    std::string text = status.str();
    if (train::due(done, cfg.train.log_every, last)) {
      result.last_loss = interval.mean_loss();
      run.add(interval.close(done, lr, cfg.loss.keypoint > 0, text));
    }
    if (train::due(done, cfg.train.val_every, last) && run.main()) {
      auto j = validation_line(model, val_batches, d.points, cfg, done);
      result.val_recon = j["val_recon"].get<double>();
      run.add(j);
      log << "\ntokenizer train: step " << done << " " << j.dump() << "\n";
    }
    progress.advance(1, text);
    const bool stopping = opt.stop_after > 0 && done - start_step >= opt.stop_after;
    if ((train::due(done, cfg.train.save_every, last) || stopping) && run.main()) {
      save_model_folder(opt.out_dir, cfg, model, {{"step", std::to_string(done)}, {"data", opt.data_dir}});
      run.checkpoint(done, adam, io::module_tensors(*model), {}, log);
    }
    if (stopping) {
      result.steps = done;
      log << "\ntokenizer train: stopped after " << opt.stop_after << " steps at step " << done
          << " (continue with --resume)\n";
      return result;
    }
  }
  progress.finish();
  result.steps = last;
  if (start_step >= last) log << "tokenizer train: already at step " << start_step << "; nothing to do\n";
  return result;
}

}  // namespace hoi::tokenizer

#include "hoi/tokenizer/model.h"

#include <torch/torch.h>

#include "hoi/core/error.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/geometry/rotation.h"

namespace hoi::tokenizer {

namespace nn = torch::nn;
namespace L = data::layout;
namespace geo = hoi::geometry;

namespace {
constexpr int kHandFeatures = L::kHandDim;      // 99
constexpr int kObjectFeatures = L::kObjectDim;  // 10
constexpr double kPointScale = 10.0;            // metres -> decimetres for PointNet's inputs
// object_frame_hands: per hand, the wrist in the object's frame (translation in decimetres, 6D
// rotation) as extra encoder inputs; the decoder adds a gate logit to those.
constexpr int kObjectFrameDim = 9;
constexpr int kHandExtra = kObjectFrameDim + 1;
constexpr double kRelScale = 10.0;  // metres -> decimetres for object-frame translations

// Each wrist's pose in the object's frame, [..., 2, 9]: (R_o^T (t_h - t_o) in decimetres,
// 6D of R_o^T R_h) for the left and the right hand.
torch::Tensor wrists_in_object_frame(const torch::Tensor& frames) {
  auto RoT = geo::rot6d_to_matrix(frames.narrow(-1, L::kObject + 1, 6)).transpose(-1, -2);
  auto to = frames.narrow(-1, L::kObject + 7, 3);
  std::vector<torch::Tensor> out;
  for (int off : {L::kLeft, L::kRight}) {
    auto Rh = geo::rot6d_to_matrix(frames.narrow(-1, off, 6));
    auto th = frames.narrow(-1, off + L::kHandTrans, 3);
    auto r = torch::matmul(RoT, (th - to).unsqueeze(-1)).squeeze(-1) * kRelScale;
    out.push_back(torch::cat({r, geo::matrix_to_rot6d(torch::matmul(RoT, Rh))}, -1));
  }
  return torch::stack(out, -2);
}

// [B, D, T'] <-> [B*T', D]
torch::Tensor flat(const torch::Tensor& z) { return z.permute({0, 2, 1}).reshape({-1, z.size(1)}); }
torch::Tensor unflat(const torch::Tensor& q, int64_t B) { return q.reshape({B, -1, q.size(1)}).permute({0, 2, 1}); }
}  // namespace

torch::Tensor subsample_points(const torch::Tensor& points, int n) {
  check(points.dim() == 2 && points.size(1) == 3 && points.size(0) >= n,
        "subsample_points: expects [P >= " + std::to_string(n) + ", 3] points");
  auto idx = torch::linspace(0, static_cast<double>(points.size(0) - 1), n).round().to(torch::kLong);
  return points.index_select(0, idx);
}

HoiVqVaeImpl::HoiVqVaeImpl(const ModelConfig& c) : config_(c) {
  check(!c.object_frame_hands || (c.variant == Variant::decomposed && !c.relative_hands),
        "tokenizer config: model.object_frame_hands needs the decomposed variant and relative_hands false");
  check(c.code_phases >= 0 && (c.code_phases == 0 || c.variant == Variant::decomposed),
        "tokenizer config: model.code_phases must be 0 (off) or positive, and needs the decomposed variant");
  const int W = c.width, D = c.code_dim;
  const int extra = c.object_frame_hands ? kHandExtra : 0;
  auto enc = [&](int in, int depth) { return MotionEncoder(in, W, D, c.down_t, depth, c.dilation_growth); };
  auto dec = [&](int out) { return MotionDecoder(D, W, out, c.down_t, c.depth, c.dilation_growth); };
  auto proj = [&] { return nn::Conv1d(nn::Conv1dOptions(D, D, 1)); };
  switch (c.variant) {
    case Variant::decomposed:
      pointnet_ = register_module("pointnet", PointNet(c.pointnet_width, D));
      cond_hand_ = register_module("cond_hand", nn::Linear(D, W));
      cond_object_ = register_module("cond_object", nn::Linear(D, W));
      handedness_ = register_module("handedness", nn::Embedding(2, W));
      hand_enc_ = register_module("hand_encoder", enc(kHandFeatures + (extra ? kObjectFrameDim : 0), c.depth));
      object_enc_ = register_module("object_encoder", enc(kObjectFeatures, c.depth));
      motion_enc_ = register_module("object_motion_encoder", enc(kObjectFeatures, 1));
      object_dec_ = register_module("object_decoder", dec(kObjectFeatures));
      hand_dec_ = register_module("hand_decoder", dec(2 * (kHandFeatures + extra)));
      proj_left_ = register_module("proj_left", proj());
      proj_right_ = register_module("proj_right", proj());
      proj_object_ = register_module("proj_object", proj());
      hand_q_ = register_module("hand_codebook", EmaQuantizer(c.hand_codes, D, c.ema_decay, c.dead_ratio));
      object_q_ = register_module("object_codebook", EmaQuantizer(c.object_codes, D, c.ema_decay, c.dead_ratio));
      if (c.code_phases > 0) {
        phase_hand_enc_ = register_module("phase_hand_encoder", nn::Embedding(c.code_phases, W));
        phase_object_enc_ = register_module("phase_object_encoder", nn::Embedding(c.code_phases, W));
        phase_hand_dec_ = register_module("phase_hand_decoder", nn::Embedding(c.code_phases, W));
        phase_object_dec_ = register_module("phase_object_decoder", nn::Embedding(c.code_phases, W));
      }
      break;
    case Variant::joint:
      pointnet_ = register_module("pointnet", PointNet(c.pointnet_width, D));
      cond_hand_ = register_module("cond", nn::Linear(D, W));
      hand_enc_ = register_module("encoder", enc(L::kFrameDim, c.depth));
      hand_dec_ = register_module("decoder", dec(L::kFrameDim));
      hand_q_ = register_module("codebook", EmaQuantizer(c.object_codes, D, c.ema_decay, c.dead_ratio));
      break;
    case Variant::separate:
      hand_enc_ = register_module("hand_encoder", enc(kHandFeatures, c.depth));
      object_enc_ = register_module("object_encoder", enc(kObjectFeatures, c.depth));
      hand_dec_ = register_module("hand_decoder", dec(kHandFeatures));
      object_dec_ = register_module("object_decoder", dec(kObjectFeatures));
      hand_q_ = register_module("hand_codebook", EmaQuantizer(c.hand_codes, D, c.ema_decay, c.dead_ratio));
      object_q_ = register_module("object_codebook", EmaQuantizer(c.object_codes, D, c.ema_decay, c.dead_ratio));
      break;
  }
  mean_ = register_buffer("feature_mean", torch::zeros({L::kFrameDim}));
  std_ = register_buffer("feature_std", torch::ones({L::kFrameDim}));
}

int64_t HoiVqVaeImpl::token_reach_frames(int s) const {
  check(s >= 0 && s < num_streams(), "HoiVqVae: no token stream " + std::to_string(s));
  if (config_.variant == Variant::decomposed && s == 2) return -1;
  // A hand token (or the joint one, or either of `separate`) reaches the decode through one
  // decoder only; the hands' 1x1 projections and the per-window phase embeddings add nothing.
  return (config_.variant == Variant::separate && s == 2 ? object_dec_ : hand_dec_)->reach_frames();
}

EmaQuantizer& HoiVqVaeImpl::codebook(int i) {
  check(i >= 0 && i < num_codebooks(), "HoiVqVae: no codebook " + std::to_string(i));
  return i == 0 ? hand_q_ : object_q_;
}

void HoiVqVaeImpl::set_normalization(const torch::Tensor& mean, const torch::Tensor& std) {
  check(mean.numel() == L::kFrameDim && std.numel() == L::kFrameDim,
        "HoiVqVae: normalisation needs 208 means and stds");
  check(torch::isfinite(mean).all().item<bool>() && (std > 0).all().item<bool>(),
        "HoiVqVae: normalisation statistics must be finite with positive std");
  torch::NoGradGuard ng;
  mean_.copy_(mean.reshape({-1}));
  std_.copy_(std.reshape({-1}));
}

namespace {
// Adds sign * object translation to both hands' translations.
torch::Tensor shift_hands(const torch::Tensor& f, double sign) {
  auto obj = f.narrow(-1, L::kObject + 7, 3);
  auto left = f.narrow(-1, L::kLeft + L::kHandTrans, 3) + sign * obj;
  auto right = f.narrow(-1, L::kRight + L::kHandTrans, 3) + sign * obj;
  return torch::cat({f.narrow(-1, 0, L::kHandTrans), left, f.narrow(-1, L::kRight, L::kHandTrans), right,
                     f.narrow(-1, L::kObject, L::kObjectDim)},
                    -1);
}
}  // namespace

torch::Tensor HoiVqVaeImpl::to_feature_space(const torch::Tensor& frames) const {
  return config_.relative_hands ? shift_hands(frames, -1.0) : frames;
}
torch::Tensor HoiVqVaeImpl::from_feature_space(const torch::Tensor& features) const {
  return config_.relative_hands ? shift_hands(features, 1.0) : features;
}
torch::Tensor HoiVqVaeImpl::normalize(const torch::Tensor& frames) const {
  return (to_feature_space(frames) - mean_) / std_;
}
torch::Tensor HoiVqVaeImpl::denormalize(const torch::Tensor& features) const {
  return from_feature_space(features * std_ + mean_);
}

void HoiVqVaeImpl::check_input(const torch::Tensor& x, const torch::Tensor& points, const char* what) const {
  const int f = config_.frames_per_code();
  check(x.dim() == 3 && x.size(2) == L::kFrameDim && x.size(1) > 0 && x.size(1) % f == 0,
        std::string("HoiVqVae::") + what + ": expects features [B, T, 208] with T a positive multiple of " +
            std::to_string(f) + ", got " + c10::str(x.sizes()));
  if (pointnet_)
    check(points.defined() && points.dim() == 3 && points.size(0) == x.size(0) && points.size(2) == 3,
          std::string("HoiVqVae::") + what + ": expects object points [B, P, 3] for the batch of " +
              std::to_string(x.size(0)));
}

torch::Tensor HoiVqVaeImpl::shape_feature(const torch::Tensor& points) {
  if (!pointnet_) return {};
  return pointnet_->forward(points * kPointScale);
}

torch::Tensor HoiVqVaeImpl::first_phase(const torch::Tensor& phase, int64_t B, const torch::Device& device) const {
  if (!phase.defined()) return torch::zeros({B}, torch::TensorOptions().dtype(torch::kLong).device(device));
  check(phase.dim() == 1 && phase.size(0) == B, "HoiVqVae: expects one first-window phase per row, [" +
                                                    std::to_string(B) + "], got " + c10::str(phase.sizes()));
  return phase.to(device, torch::kLong).remainder(config_.code_phases);
}

torch::Tensor HoiVqVaeImpl::phase_condition(nn::Embedding table, const torch::Tensor& phase, int64_t windows,
                                            int64_t repeat) const {
  auto idx = (phase.unsqueeze(1) + torch::arange(windows, phase.options()).unsqueeze(0)).remainder(config_.code_phases);
  if (repeat > 1) idx = idx.repeat_interleave(repeat, 1);
  return table->forward(idx).permute({0, 2, 1});  // [B, W, windows * repeat]
}

std::vector<torch::Tensor> HoiVqVaeImpl::latents(const torch::Tensor& x, const torch::Tensor& c,
                                                 const torch::Tensor& phase) {
  auto xt = x.transpose(1, 2);  // [B, 208, T]
  const int64_t B = x.size(0);
  if (config_.variant == Variant::joint) return {hand_enc_->forward(xt, cond_hand_->forward(c))};
  auto hands = torch::cat({xt.narrow(1, L::kLeft, kHandFeatures), xt.narrow(1, L::kRight, kHandFeatures)}, 0);
  if (config_.object_frame_hands) {
    auto rel = wrists_in_object_frame(denormalize(x)).permute({2, 0, 3, 1}).reshape({2 * B, kObjectFrameDim, -1});
    hands = torch::cat({hands, rel.to(hands.dtype())}, 1);  // [2B, 108, T]
  }
  auto obj = xt.narrow(1, L::kObject, kObjectFeatures);
  torch::Tensor zh, zo;
  if (config_.variant == Variant::decomposed) {
    auto side = torch::cat({torch::zeros({B}, torch::kLong), torch::ones({B}, torch::kLong)}).to(x.device());
    auto cond = cond_hand_->forward(c).repeat({2, 1}) + handedness_->forward(side);
    auto cond_o = cond_object_->forward(c);
    if (phase.defined()) {
      const int64_t windows = x.size(1) / config_.frames_per_code();
      cond =
          cond.unsqueeze(2) + phase_condition(phase_hand_enc_, phase.repeat({2}), windows, config_.frames_per_code());
      cond_o = cond_o.unsqueeze(2) + phase_condition(phase_object_enc_, phase, windows, config_.frames_per_code());
    }
    zh = hand_enc_->forward(hands, cond);
    zo = object_enc_->forward(obj, cond_o);
  } else {
    zh = hand_enc_->forward(hands);
    zo = object_enc_->forward(obj);
  }
  return {zh.narrow(0, 0, B), zh.narrow(0, B, B), zo};
}

torch::Tensor HoiVqVaeImpl::decode_latents(std::vector<torch::Tensor> z, const torch::Tensor& c,
                                           const torch::Tensor& phase, const torch::Tensor& object_motion) {
  if (config_.variant == Variant::joint) return hand_dec_->forward(z[0] + c.unsqueeze(2)).transpose(1, 2);
  if (config_.variant == Variant::separate) {
    const int64_t B = z[0].size(0);
    auto hands = hand_dec_->forward(torch::cat({z[0], z[1]}, 0));  // [2B, 99, T]
    auto obj = object_dec_->forward(z[2]);
    return torch::cat({hands.narrow(0, 0, B), hands.narrow(0, B, B), obj}, 1).transpose(1, 2);
  }
  auto cc = c.unsqueeze(2);
  torch::Tensor phase_o, phase_h;  // undefined without code_phases
  if (phase.defined()) {
    phase_o = phase_condition(phase_object_dec_, phase, z[2].size(2), 1);
    phase_h = phase_condition(phase_hand_dec_, phase, z[2].size(2), 1);
  }
  auto obj = object_motion.defined() ? object_motion.transpose(1, 2)
                                     : object_dec_->forward(z[2] + cc, phase_o);  // D_o(ẑ_o + c_o)
  // The hand decoder reads the object latent and the decoded object motion without training
  // them: the object branch learns from the object's reconstruction alone, so hand losses
  // (the geometric ones above all) cannot trade object accuracy for hand accuracy.
  auto h = proj_left_->forward(z[0]) + proj_right_->forward(z[1]) + proj_object_->forward(z[2].detach()) + cc +
           motion_enc_->forward(obj.detach());
  auto hands = hand_dec_->forward(h, phase_h);  // [B, 198, T] (218 with object_frame_hands)
  if (config_.object_frame_hands) hands = compose_hands(hands, obj.detach().expand({hands.size(0), -1, -1}));
  return torch::cat({hands, obj.expand({hands.size(0), -1, -1})}, 1).transpose(1, 2);
}

torch::Tensor HoiVqVaeImpl::compose_hands(const torch::Tensor& hands, const torch::Tensor& obj) const {
  auto ht = hands.transpose(1, 2);  // [B, T, 218]
  auto om =
      obj.transpose(1, 2) * std_.narrow(0, L::kObject, kObjectFeatures) + mean_.narrow(0, L::kObject, kObjectFeatures);
  auto Ro = geo::rot6d_to_matrix(om.narrow(-1, 1, 6));
  auto to = om.narrow(-1, 7, 3);
  // The object-frame rotation is predicted as an offset from the identity, so a fresh decoder
  // starts from a well-conditioned rotation.
  auto identity6 = torch::tensor({1.0, 0.0, 0.0, 1.0, 0.0, 0.0}, ht.options());
  std::vector<torch::Tensor> parts;
  for (int s = 0; s < 2; ++s) {
    const int off = s == 0 ? L::kLeft : L::kRight;
    auto mean = mean_.narrow(0, off, kHandFeatures), std = std_.narrow(0, off, kHandFeatures);
    auto world = ht.narrow(-1, s * kHandFeatures, kHandFeatures) * std + mean;
    auto ex = ht.narrow(-1, 2 * kHandFeatures + s * kHandExtra, kHandExtra);
    auto g = torch::sigmoid(ex.narrow(-1, kObjectFrameDim, 1));
    auto t_obj = torch::matmul(Ro, (ex.narrow(-1, 0, 3) / kRelScale).unsqueeze(-1)).squeeze(-1) + to;
    auto R_obj = torch::matmul(Ro, geo::rot6d_to_matrix(ex.narrow(-1, 3, 6) + identity6));
    auto wrist = g * geo::matrix_to_rot6d(R_obj) + (1 - g) * world.narrow(-1, 0, 6);
    auto trans = g * t_obj + (1 - g) * world.narrow(-1, L::kHandTrans, 3);
    auto full = torch::cat({wrist, world.narrow(-1, 6, L::kHandTrans - 6), trans}, -1);
    parts.push_back((full - mean) / std);
  }
  return torch::cat(parts, -1).transpose(1, 2);  // [B, 198, T]
}

void HoiVqVaeImpl::freeze(const std::string& part) {
  if (part == "none") return;
  check(config_.variant == Variant::decomposed && (part == "hands" || part == "encoders"),
        "HoiVqVae::freeze: '" + part + "' is not a part of the " + to_string(config_.variant) +
            " tokenizer; choose none, or hands or encoders with the decomposed variant");
  std::vector<std::string> fixed = {"pointnet.",     "cond_hand.",          "handedness.",
                                    "hand_encoder.", "phase_hand_encoder.", "hand_codebook."};
  if (part == "encoders")
    for (const char* p : {"cond_object.", "object_encoder.", "phase_object_encoder.", "object_codebook."})
      fixed.emplace_back(p);
  for (auto& p : named_parameters(true))
    for (const auto& prefix : fixed)
      if (p.key().rfind(prefix, 0) == 0) p.value().requires_grad_(false);
  frozen_codebook_[0] = true;
  frozen_codebook_[1] = part == "encoders";
  train(is_training());
}

void HoiVqVaeImpl::train(bool on) {
  torch::nn::Module::train(on);
  for (int i = 0; i < num_codebooks(); ++i)
    if (frozen_codebook_[i]) codebook(i)->eval();
}

VqOutput HoiVqVaeImpl::forward(const torch::Tensor& x, const torch::Tensor& points, double mask_prob,
                               const torch::Tensor& phase) {
  check_input(x, points, "forward");
  const int64_t B = x.size(0);
  auto c = shape_feature(points);
  torch::Tensor ph;
  if (config_.code_phases > 0)
    ph = phase.defined() || !is_training()
             ? first_phase(phase, B, x.device())
             : torch::randint(config_.code_phases, {B}, torch::TensorOptions().dtype(torch::kLong).device(x.device()));
  auto z = latents(x, c, ph);
  VqOutput out;
  std::vector<torch::Tensor> q(z.size()), codes(z.size());
  // Streams that share a codebook are quantised in one call, so its EMA update sees them all:
  // both hands (decomposed, separate), or the one joint stream.
  auto quantise = [&](const std::vector<size_t>& streams) {
    std::vector<torch::Tensor> flats;
    for (size_t s : streams) flats.push_back(flat(z[s]));
    const int book = stream_codebook(static_cast<int>(streams.front()));
    auto qo = codebook(book)->forward(torch::cat(flats, 0), static_cast<int64_t>(streams.size()));
    out.commit = out.commit + qo.commit * static_cast<double>(streams.size());
    out.perplexity[book] = qo.perplexity;
    const int64_t n = flats.front().size(0);
    for (size_t k = 0; k < streams.size(); ++k) {
      q[streams[k]] = unflat(qo.quantized.narrow(0, static_cast<int64_t>(k) * n, n), B);
      codes[streams[k]] = qo.codes.narrow(0, static_cast<int64_t>(k) * n, n).view({B, -1});
    }
  };
  out.commit = torch::zeros({}, x.options());
  if (z.size() == 1) {
    quantise({0});
  } else {
    quantise({0, 1});
    quantise({2});
  }
  if (!config_.quantize) q = z;  // diagnostic autoencoder: latents pass unquantised
  if (is_training() && mask_prob > 0 && config_.variant == Variant::decomposed) {
    for (auto& t : q) t = t * torch::bernoulli(torch::full({B, 1, 1}, 1.0 - mask_prob, t.options()));
  }
  out.recon = decode_latents(q, c, ph);
  out.codes = torch::stack(codes, 2);
  return out;
}

std::vector<torch::Tensor> HoiVqVaeImpl::encoder_latents(const torch::Tensor& x, const torch::Tensor& points,
                                                         const torch::Tensor& phase) {
  check_input(x, points, "encode");
  torch::NoGradGuard ng;
  torch::Tensor ph;
  if (config_.code_phases > 0) ph = first_phase(phase, x.size(0), x.device());
  return latents(x, shape_feature(points), ph);
}

torch::Tensor HoiVqVaeImpl::encode(const torch::Tensor& x, const torch::Tensor& points, const torch::Tensor& phase) {
  auto z = encoder_latents(x, points, phase);
  std::vector<torch::Tensor> codes;
  for (size_t s = 0; s < z.size(); ++s)
    codes.push_back(codebook(stream_codebook(static_cast<int>(s)))->nearest(flat(z[s])).view({x.size(0), -1}));
  return torch::stack(codes, 2);
}

torch::Tensor HoiVqVaeImpl::decode(const torch::Tensor& codes, const torch::Tensor& points, const torch::Tensor& phase,
                                   const torch::Tensor& object_motion) {
  check(codes.dim() == 3 && codes.size(2) == num_streams() && codes.size(1) > 0,
        "HoiVqVae::decode: expects token ids [B, T', " + std::to_string(num_streams()) + "], got " +
            c10::str(codes.sizes()));
  if (pointnet_)
    check(points.defined() && points.dim() == 3 && (points.size(0) == codes.size(0) || points.size(0) == 1),
          "HoiVqVae::decode: expects object points [B, P, 3] for the batch, or [1, P, 3] for every row");
  torch::NoGradGuard ng;
  std::vector<torch::Tensor> z;
  for (int s = 0; s < num_streams(); ++s)
    z.push_back(codebook(stream_codebook(s))->lookup(codes.select(2, s)).permute({0, 2, 1}));
  const int64_t B = codes.size(0), W = codes.size(1);
  if (object_motion.defined())
    check(config_.variant == Variant::decomposed && object_motion.dim() == 3 &&
              (object_motion.size(0) == B || object_motion.size(0) == 1) &&
              object_motion.size(1) == W * config_.frames_per_code() && object_motion.size(2) == kObjectFeatures,
          "HoiVqVae::decode: a given object motion needs the decomposed variant and shape [B or 1, T, 10], got " +
              c10::str(object_motion.sizes()));
  torch::Tensor ph;
  if (config_.code_phases > 0) ph = first_phase(phase, B, codes.device());
  return decode_latents(z, shape_feature(points), ph, object_motion);
}

HoiVqVaeImpl::HandTrace HoiVqVaeImpl::hand_trace(const torch::Tensor& codes, const torch::Tensor& points,
                                                 const torch::Tensor& object_motion, const torch::Tensor& phase) {
  check(config_.variant == Variant::decomposed, "HoiVqVae::hand_trace: needs the decomposed variant");
  check(codes.dim() == 3 && codes.size(0) == 1 && codes.size(2) == 3 && points.defined() && points.dim() == 3 &&
            points.size(0) == 1 && object_motion.dim() == 3 && object_motion.size(0) == 1 &&
            object_motion.size(1) == codes.size(1) * config_.frames_per_code() &&
            object_motion.size(2) == kObjectFeatures,
        "HoiVqVae::hand_trace: expects one row of codes [1, T', 3], points [1, P, 3] and object motion [1, T, 10]");
  torch::NoGradGuard ng;
  HandTrace tr;
  for (int s = 0; s < 3; ++s)
    tr.z.push_back(codebook(stream_codebook(s))->lookup(codes.select(2, s)).permute({0, 2, 1}));
  const int64_t W = codes.size(1);
  torch::Tensor phase_h;
  if (config_.code_phases > 0) phase_h = phase_condition(phase_hand_dec_, first_phase(phase, 1, codes.device()), W, 1);
  tr.object = object_motion.transpose(1, 2);
  // decode_latents' hand decoder input
  auto h = proj_left_->forward(tr.z[0]) + proj_right_->forward(tr.z[1]) + proj_object_->forward(tr.z[2]) +
           shape_feature(points).unsqueeze(2) + motion_enc_->forward(tr.object);
  tr.decoder = hand_dec_->trace(h, phase_h);
  return tr;
}

torch::Tensor HoiVqVaeImpl::decode_hand_candidates(const HandTrace& tr, int s, int64_t t,
                                                   const torch::Tensor& candidates, int64_t* f0, int64_t* f1) {
  const int64_t W = tr.z[0].size(2);
  check((s == 0 || s == 1) && t >= 0 && t < W && candidates.dim() == 1 && candidates.numel() > 0,
        "HoiVqVae::decode_hand_candidates: expects hand stream 0 or 1, a window of the trace and codes [K]");
  torch::NoGradGuard ng;
  const int64_t K = candidates.size(0);
  auto e = codebook(0)->lookup(candidates.view({K, 1})).permute({0, 2, 1});  // [K, D, 1]
  auto& proj = s == 0 ? proj_left_ : proj_right_;
  // The projections are pointwise: a new code changes the decoder's input at its own window only.
  auto changed =
      tr.decoder.z.narrow(2, t, 1) + proj->forward(e) - proj->forward(tr.z[static_cast<size_t>(s)].narrow(2, t, 1));
  auto hands = hand_dec_->forward_changed(tr.decoder, changed, t, t + 1, f0, f1);
  auto obj = tr.object.narrow(2, *f0, *f1 - *f0).expand({K, -1, -1});
  if (config_.object_frame_hands) hands = compose_hands(hands, obj);
  return torch::cat({hands, obj}, 1).transpose(1, 2);
}

}  // namespace hoi::tokenizer

#include "hoi/tokenizer/same_work.h"

#include <torch/nn/functional/loss.h>
#include <torch/torch.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <iostream>

#include "hoi/core/adamw.h"
#include "hoi/core/error.h"
#include "hoi/core/parallel.h"
#include "hoi/core/stopwatch.h"
#include "hoi/tokenizer/networks.h"
#include "hoi/tokenizer/quantizer.h"
#include "hoi/tokenizer/trainer.h"

namespace hoi::tokenizer {
namespace {

constexpr int kHand = 99, kObject = 10, kFrame = 2 * kHand + kObject;

torch::Tensor flat(const torch::Tensor& z) { return z.permute({0, 2, 1}).reshape({-1, z.size(1)}); }
torch::Tensor unflat(const torch::Tensor& q, int64_t B) { return q.reshape({B, -1, q.size(1)}).permute({0, 2, 1}); }

// The official graph (see the header), channels-first throughout.
class ReferenceTokenizerImpl : public torch::nn::Module {
 public:
  ReferenceTokenizerImpl(const SameWorkOptions& o, int width) {
    const int W = width;
    hand_enc_ = register_module("hand_encoder", MotionEncoder(kHand, W, W, o.down_t, o.depth, o.growth));
    object_enc_ = register_module("object_encoder", MotionEncoder(kObject, W, W, o.down_t, o.depth, o.growth));
    object_dec_ = register_module("object_decoder", MotionDecoder(W, W, kObject, o.down_t, o.depth, o.growth));
    hand_dec_ = register_module("hand_decoder", MotionDecoder(2 * W, W, kHand, o.down_t, o.depth, o.growth));
    for (int i = 0; i < 4; ++i) side_[i] = register_parameter("side" + std::to_string(i), torch::randn({W}) * 0.02);
    hand_q_ = register_module("hand_codebook", EmaQuantizer(o.codes, W));
    object_q_ = register_module("object_codebook", EmaQuantizer(o.codes, W));
  }

  // Training forward: (reconstruction [B, 208, T], commitment).
  std::pair<torch::Tensor, torch::Tensor> forward(const torch::Tensor& xt) {
    const int64_t B = xt.size(0);
    auto [zh, zo] = encode_latents(xt);
    auto qh = hand_q_->forward(flat(zh), 2);
    auto qo = object_q_->forward(flat(zo));
    auto recon = decode_latents(unflat(qh.quantized, 2 * B), unflat(qo.quantized, B));
    return {recon, (qh.commit + qo.commit) / 2};
  }

  // Inference: nearest codes, then the decode from the code vectors with the decoder's per-hand offsets.
  torch::Tensor reconstruct(const torch::Tensor& xt) {
    const int64_t B = xt.size(0);
    auto [zh, zo] = encode_latents(xt);
    auto hands = unflat(hand_q_->lookup(hand_q_->nearest(flat(zh))), 2 * B) + side_offsets(2, 3, B);
    auto obj = unflat(object_q_->lookup(object_q_->nearest(flat(zo))), B);
    return decode_latents(hands, obj);
  }

 private:
  // Learned offsets of the left (row block 0) and right hand (block 1): [2B, W, 1].
  torch::Tensor side_offsets(int left, int right, int64_t B) const {
    return torch::cat(
        {side_[left].view({1, -1, 1}).expand({B, -1, 1}), side_[right].view({1, -1, 1}).expand({B, -1, 1})}, 0);
  }
  std::pair<torch::Tensor, torch::Tensor> encode_latents(const torch::Tensor& xt) {
    const int64_t B = xt.size(0);
    auto hands = torch::cat({xt.narrow(1, 0, kHand), xt.narrow(1, kHand, kHand)}, 0);
    return {hand_enc_->forward(hands) + side_offsets(0, 1, B), object_enc_->forward(xt.narrow(1, 2 * kHand, kObject))};
  }
  torch::Tensor decode_latents(const torch::Tensor& hands, const torch::Tensor& obj) {
    const int64_t B = obj.size(0);
    auto motion = object_dec_->forward(obj);
    auto again = object_enc_->forward(motion).repeat({2, 1, 1});
    auto h = hand_dec_->forward(torch::cat({hands, again}, 1));  // [2B, 99, T]
    return torch::cat({h.narrow(0, 0, B), h.narrow(0, B, B), motion}, 1);
  }

  MotionEncoder hand_enc_{nullptr}, object_enc_{nullptr};
  MotionDecoder hand_dec_{nullptr}, object_dec_{nullptr};
  torch::Tensor side_[4];  // encoder left, right; decoder left, right
  EmaQuantizer hand_q_{nullptr}, object_q_{nullptr};
};
TORCH_MODULE(ReferenceTokenizer);

SameWorkSpeed time_width(const SameWorkOptions& o, int width) {
  ConvolutionThreads conv_threads;  // as train_tokenizer runs its steps
  torch::manual_seed(o.seed);
  ReferenceTokenizer model(o, width);
  AdamW adam(*model, kTokenizerAdamW);
  SameWorkSpeed r;
  r.width = width;
  for (const auto& p : model->parameters()) r.parameters += p.numel();
  auto x = torch::randn({o.batch, kFrame, o.window});
  model->train();
  double total = 0;
  for (int s = 0; s <= o.steps; ++s) {  // step 0 warms up (and initialises the codebooks)
    const auto t = std::chrono::steady_clock::now();
    auto [recon, commit] = model->forward(x);
    auto loss = torch::smooth_l1_loss(recon, x) + o.commit * commit;
    model->zero_grad();
    loss.backward();
    adam.step(o.lr, 0.0);
    if (s > 0) total += seconds_since(t);
  }
  r.seconds_per_step = total / o.steps;
  r.step_frames_per_s = o.batch * o.window / r.seconds_per_step;

  model->eval();
  torch::NoGradGuard ng;
  auto xf = torch::randn({o.forward_batch, kFrame, o.window});
  double forward = 0;
  for (int s = 0; s <= o.forward_repeats; ++s) {
    const auto t = std::chrono::steady_clock::now();
    model->reconstruct(xf);
    if (s > 0) forward += seconds_since(t);
  }
  r.forward_frames_per_s = static_cast<double>(o.forward_batch) * o.window * o.forward_repeats / forward;
  std::cerr << "tokenizer bench --same-work: width " << width << " (" << r.parameters << " parameters): training step "
            << r.seconds_per_step << " s at batch " << o.batch << " x " << o.window << ", encode + decode "
            << r.forward_frames_per_s << " frames/s at batch " << o.forward_batch << "\n";
  return r;
}

}  // namespace

nlohmann::json SameWorkResult::to_json() const {
  nlohmann::json j{{"threads", threads},       {"batch", options.batch},
                   {"window", options.window}, {"forward_batch", options.forward_batch},
                   {"codes", options.codes},   {"depth", options.depth},
                   {"down_t", options.down_t}, {"models", nlohmann::json::array()}};
  for (const auto& m : models)
    j["models"].push_back({{"width", m.width},
                           {"parameters", m.parameters},
                           {"seconds_per_step", m.seconds_per_step},
                           {"step_frames_per_s", m.step_frames_per_s},
                           {"forward_frames_per_s", m.forward_frames_per_s}});
  return j;
}

SameWorkResult run_same_work_bench(const SameWorkOptions& o) {
  check(!o.widths.empty(), "tokenizer bench --same-work: give at least one width (--widths 512,256)");
  for (int w : o.widths)
    check(w > 0 && w <= 4096, "tokenizer bench --same-work: a width must be in 1..4096, got " + std::to_string(w));
  check(o.codes > 1 && o.depth > 0 && o.down_t >= 0 && o.down_t <= 6 && o.growth > 0,
        "tokenizer bench --same-work: codes > 1, depth > 0, down_t in 0..6 and growth > 0 are needed");
  check(o.batch > 0 && o.steps > 0 && o.forward_batch > 0 && o.forward_repeats > 0,
        "tokenizer bench --same-work: --batch, --steps, --forward-batch and --forward-repeats must be positive");
  check(o.window > 0 && o.window % (1 << o.down_t) == 0,
        "tokenizer bench --same-work: --window must be a positive multiple of " + std::to_string(1 << o.down_t) +
            " frames (one code)");
  SameWorkResult out;
  out.threads = compute_threads();
  out.options = o;
  for (int w : o.widths) out.models.push_back(time_width(o, w));
  return out;
}

}  // namespace hoi::tokenizer

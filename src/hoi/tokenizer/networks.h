// The convolutional pieces of the tokenizer (T2M-GPT-style): dilated residual stacks, a motion
// encoder with 2^down_t temporal down-sampling, the matching decoder, and a PointNet shape
// encoder. Tensors are channels-first [B, C, T].
#pragma once
#include <torch/nn/module.h>
#include <torch/nn/modules/container/sequential.h>
#include <torch/nn/modules/conv.h>
#include <torch/nn/modules/linear.h>
#include <torch/types.h>

#include <vector>

namespace hoi::tokenizer {

// x + conv1x1(relu(conv3_dilated(relu(x)))), blocks with dilations growth^(depth-1) … 1.
class ResStackImpl : public torch::nn::Module {
 public:
  ResStackImpl(int width, int depth, int growth);
  torch::Tensor forward(torch::Tensor x);
  // Samples either side of an input sample that its change can move in the output.
  int64_t reach() const;
  // forward() that appends each block's input to `inputs` (MotionDecoder::trace).
  torch::Tensor forward_traced(torch::Tensor x, std::vector<torch::Tensor>* inputs);
  // forward() on the samples a change of the input on [*lo, *hi) reaches (MotionDecoder::
  // forward_changed): `cur` the changed rows there; reads the block inputs refs[*next], … and
  // advances *next past them; updates [*lo, *hi) to the output's range.
  torch::Tensor forward_changed(const std::vector<torch::Tensor>& refs, size_t* next, torch::Tensor cur, int64_t* lo,
                                int64_t* hi);

 private:
  std::vector<torch::nn::Conv1d> dilated_, pointwise_;
};
TORCH_MODULE(ResStack);

// in [B, C_in, T] -> [B, code_dim, T / 2^down_t]. An optional condition, [B, width] (broadcast
// over time) or [B, width, T], is added after the first convolution.
class MotionEncoderImpl : public torch::nn::Module {
 public:
  MotionEncoderImpl(int in_channels, int width, int code_dim, int down_t, int depth, int growth);
  torch::Tensor forward(const torch::Tensor& x, const torch::Tensor& condition = {});

 private:
  torch::nn::Conv1d in_{nullptr}, out_{nullptr};
  std::vector<torch::nn::Conv1d> down_;
  std::vector<ResStack> res_;
};
TORCH_MODULE(MotionEncoder);

// [B, code_dim, T'] -> [B, out_channels, T' * 2^down_t]; an optional condition, [B, width] or
// [B, width, T'], is added after the first convolution.
class MotionDecoderImpl : public torch::nn::Module {
 public:
  MotionDecoderImpl(int code_dim, int width, int out_channels, int down_t, int depth, int growth);
  torch::Tensor forward(const torch::Tensor& z, const torch::Tensor& condition = {});
  // Output frames either side of a code's own 2^down_t frames that changing that code can move,
  // from the layers' kernels and dilations.
  int64_t reach_frames() const;

  // A forward pass of one row kept layer by layer: every activation a later pass on rows that
  // differ from it in a few input samples reads outside what those samples reach.
  struct Trace {
    torch::Tensor z, condition;    // the input [1, code_dim, n] and its condition
    std::vector<torch::Tensor> h;  // activations [1, width, ·], in the order forward_changed reads them
    torch::Tensor out;             // forward()'s output [1, out_channels, n * 2^down_t]
  };
  Trace trace(const torch::Tensor& z, const torch::Tensor& condition = {});
  // forward() of rows z [B, code_dim, n] that equal the trace's input outside samples [lo, hi)
  // (only z's samples [lo, hi) are read: `changed` [B, code_dim, hi - lo]), on the output frames
  // those samples can move, [*out_lo, *out_hi): the same numbers as forward() there, at the cost
  // of that cone instead of the whole sequence. The condition is the trace's.
  torch::Tensor forward_changed(const Trace& trace, const torch::Tensor& changed, int64_t lo, int64_t hi,
                                int64_t* out_lo, int64_t* out_hi);

 private:
  torch::nn::Conv1d in_{nullptr}, mid_{nullptr}, out_{nullptr};
  std::vector<ResStack> res_;
  std::vector<torch::nn::Conv1d> up_;
};
TORCH_MODULE(MotionDecoder);

// PointNet: a shared per-point MLP (3 -> w -> w -> out), max-pooled: points [B, P, 3] -> [B, out].
class PointNetImpl : public torch::nn::Module {
 public:
  PointNetImpl(int width, int out_dim);
  torch::Tensor forward(const torch::Tensor& points);

 private:
  torch::nn::Linear l1_{nullptr}, l2_{nullptr}, l3_{nullptr}, head_{nullptr};
};
TORCH_MODULE(PointNet);

}  // namespace hoi::tokenizer

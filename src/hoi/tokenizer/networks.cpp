#include "hoi/tokenizer/networks.h"

#include <torch/torch.h>

#include <cmath>

namespace hoi::tokenizer {

namespace nn = torch::nn;
namespace F = torch::nn::functional;

namespace {
nn::Conv1d conv(int in, int out, int k, int stride = 1, int pad = 0, int dilation = 1) {
  return nn::Conv1d(nn::Conv1dOptions(in, out, k).stride(stride).padding(pad).dilation(dilation));
}
// Samples either side that a convolution (stride 1) reads: dilation * (kernel - 1) / 2.
int64_t radius(const nn::Conv1d& c) {
  const auto& o = c->options;
  return o.dilation()->at(0) * (o.kernel_size()->at(0) - 1) / 2;
}
// c is [B, C] (the same for every time step) or [B, C, T] (one per time step).
torch::Tensor add_condition(const torch::Tensor& x, const torch::Tensor& c) {
  if (!c.defined()) return x;
  return c.dim() == 2 ? x + c.unsqueeze(2) : x + c;
}
}  // namespace

ResStackImpl::ResStackImpl(int width, int depth, int growth) {
  for (int i = 0; i < depth; ++i) {
    const int d = static_cast<int>(std::pow(growth, depth - 1 - i));
    dilated_.push_back(register_module("dilated" + std::to_string(i), conv(width, width, 3, 1, d, d)));
    pointwise_.push_back(register_module("pointwise" + std::to_string(i), conv(width, width, 1)));
  }
}

torch::Tensor ResStackImpl::forward(torch::Tensor x) {
  for (size_t i = 0; i < dilated_.size(); ++i)
    x = x + pointwise_[i]->forward(torch::relu(dilated_[i]->forward(torch::relu(x))));
  return x;
}

int64_t ResStackImpl::reach() const {
  int64_t r = 0;
  for (size_t i = 0; i < dilated_.size(); ++i) r += radius(dilated_[i]) + radius(pointwise_[i]);
  return r;
}

MotionEncoderImpl::MotionEncoderImpl(int in_channels, int width, int code_dim, int down_t, int depth, int growth) {
  in_ = register_module("in", conv(in_channels, width, 3, 1, 1));
  for (int i = 0; i < down_t; ++i) {
    down_.push_back(register_module("down" + std::to_string(i), conv(width, width, 4, 2, 1)));
    res_.push_back(register_module("res" + std::to_string(i), ResStack(width, depth, growth)));
  }
  out_ = register_module("out", conv(width, code_dim, 3, 1, 1));
}

torch::Tensor MotionEncoderImpl::forward(const torch::Tensor& x, const torch::Tensor& condition) {
  auto h = torch::relu(add_condition(in_->forward(x), condition));
  for (size_t i = 0; i < down_.size(); ++i) h = res_[i]->forward(down_[i]->forward(h));
  return out_->forward(h);
}

MotionDecoderImpl::MotionDecoderImpl(int code_dim, int width, int out_channels, int down_t, int depth, int growth) {
  in_ = register_module("in", conv(code_dim, width, 3, 1, 1));
  for (int i = 0; i < down_t; ++i) {
    res_.push_back(register_module("res" + std::to_string(i), ResStack(width, depth, growth)));
    up_.push_back(register_module("up" + std::to_string(i), conv(width, width, 3, 1, 1)));
  }
  mid_ = register_module("mid", conv(width, width, 3, 1, 1));
  out_ = register_module("out", conv(width, out_channels, 3, 1, 1));
}

torch::Tensor MotionDecoderImpl::forward(const torch::Tensor& z, const torch::Tensor& condition) {
  auto h = torch::relu(add_condition(in_->forward(z), condition));
  for (size_t i = 0; i < res_.size(); ++i) {
    h = res_[i]->forward(h);
    h = F::interpolate(h, F::InterpolateFuncOptions().scale_factor(std::vector<double>{2.0}).mode(torch::kNearest));
    h = up_[i]->forward(h);
  }
  return out_->forward(torch::relu(mid_->forward(h)));
}

int64_t MotionDecoderImpl::reach_frames() const {
  // `in` and stage i's residual stack run at 2^i samples per code, each sample fpc / 2^i frames
  // wide; a nearest-neighbour doubling spreads nothing; `up` i runs at 2^(i+1); `mid` and `out`
  // at the frame rate.
  const int64_t fpc = int64_t{1} << res_.size();
  int64_t r = radius(in_) * fpc;
  for (size_t i = 0; i < res_.size(); ++i) r += res_[i]->reach() * (fpc >> i) + radius(up_[i]) * (fpc >> (i + 1));
  return r + radius(mid_) + radius(out_);
}

PointNetImpl::PointNetImpl(int width, int out_dim) {
  l1_ = register_module("l1", nn::Linear(3, width));
  l2_ = register_module("l2", nn::Linear(width, width));
  l3_ = register_module("l3", nn::Linear(width, width));
  head_ = register_module("head", nn::Linear(width, out_dim));
}

torch::Tensor PointNetImpl::forward(const torch::Tensor& points) {
  auto h = torch::relu(l1_->forward(points));
  h = torch::relu(l2_->forward(h));
  h = l3_->forward(h);
  return head_->forward(std::get<0>(h.max(1)));
}

}  // namespace hoi::tokenizer

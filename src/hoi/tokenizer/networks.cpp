#include "hoi/tokenizer/networks.h"

#include <torch/torch.h>

#include <algorithm>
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

torch::Tensor ResStackImpl::forward_traced(torch::Tensor x, std::vector<torch::Tensor>* inputs) {
  for (size_t i = 0; i < dilated_.size(); ++i) {
    inputs->push_back(x);
    x = x + pointwise_[i]->forward(torch::relu(dilated_[i]->forward(torch::relu(x))));
  }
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

namespace {
// Rows equal to `ref` [1, C, n] except on samples [lo, hi), where they are `cur` [B, C, hi - lo]:
// their samples [a, b) with a <= lo and hi <= b, zero outside [0, n) (a convolution's padding).
torch::Tensor spliced(const torch::Tensor& ref, const torch::Tensor& cur, int64_t lo, int64_t hi, int64_t a,
                      int64_t b) {
  const int64_t B = cur.size(0), C = cur.size(1), n = ref.size(2);
  std::vector<torch::Tensor> parts;
  if (a < 0) parts.push_back(torch::zeros({B, C, -a}, cur.options()));
  const int64_t l0 = std::max<int64_t>(a, 0);
  if (lo > l0) parts.push_back(ref.narrow(2, l0, lo - l0).expand({B, C, lo - l0}));
  parts.push_back(cur);
  const int64_t r1 = std::min(b, n);
  if (r1 > hi) parts.push_back(ref.narrow(2, hi, r1 - hi).expand({B, C, r1 - hi}));
  if (b > n) parts.push_back(torch::zeros({B, C, b - n}, cur.options()));
  return torch::cat(parts, 2);
}

// A stride-1 convolution's output on every sample the change on [*lo, *hi) reaches, from the
// reference input `ref` [1, C, n] spliced with `cur`; updates [*lo, *hi) to that range.
torch::Tensor conv_changed(const nn::Conv1d& c, const torch::Tensor& ref, const torch::Tensor& cur, int64_t* lo,
                           int64_t* hi) {
  const int64_t r = radius(c), n = ref.size(2);
  const int64_t olo = std::max<int64_t>(0, *lo - r), ohi = std::min(n, *hi + r);
  auto x = spliced(ref, cur, *lo, *hi, olo - r, ohi + r);
  *lo = olo, *hi = ohi;
  const int64_t dilation = c->options.dilation()->at(0);
  return torch::conv1d(x, c->weight, c->bias, /*stride=*/at::IntArrayRef{1}, /*padding=*/at::IntArrayRef{0},
                       at::IntArrayRef{dilation});
}

torch::Tensor upsample(const torch::Tensor& h) {
  return F::interpolate(h, F::InterpolateFuncOptions().scale_factor(std::vector<double>{2.0}).mode(torch::kNearest));
}
}  // namespace

torch::Tensor ResStackImpl::forward_changed(const std::vector<torch::Tensor>& refs, size_t* next, torch::Tensor cur,
                                            int64_t* lo, int64_t* hi) {
  for (size_t i = 0; i < dilated_.size(); ++i) {
    const auto& ref = refs[(*next)++];  // the block's input
    int64_t a = *lo, b = *hi;
    auto v = conv_changed(dilated_[i], torch::relu(ref), torch::relu(cur), &a, &b);
    auto p = pointwise_[i]->forward(torch::relu(v));
    cur = spliced(ref, cur, *lo, *hi, a, b) + p;
    *lo = a, *hi = b;
  }
  return cur;
}

MotionDecoderImpl::Trace MotionDecoderImpl::trace(const torch::Tensor& z, const torch::Tensor& condition) {
  Trace t;
  t.z = z;
  t.condition = condition;
  auto h = torch::relu(add_condition(in_->forward(z), condition));
  for (size_t i = 0; i < res_.size(); ++i) {
    h = res_[i]->forward_traced(h, &t.h);
    h = upsample(h);
    t.h.push_back(h);  // up i's input
    h = up_[i]->forward(h);
  }
  t.h.push_back(h);  // mid's input
  h = torch::relu(mid_->forward(h));
  t.h.push_back(h);  // out's input
  t.out = out_->forward(h);
  return t;
}

torch::Tensor MotionDecoderImpl::forward_changed(const Trace& t, const torch::Tensor& changed, int64_t lo, int64_t hi,
                                                 int64_t* out_lo, int64_t* out_hi) {
  auto cur = conv_changed(in_, t.z, changed, &lo, &hi);
  if (t.condition.defined())
    cur = cur + (t.condition.dim() == 2 ? t.condition.unsqueeze(2) : t.condition.narrow(2, lo, hi - lo));
  cur = torch::relu(cur);
  size_t next = 0;
  for (size_t i = 0; i < res_.size(); ++i) {
    cur = res_[i]->forward_changed(t.h, &next, cur, &lo, &hi);
    cur = upsample(cur);
    lo *= 2, hi *= 2;
    cur = conv_changed(up_[i], t.h[next++], cur, &lo, &hi);
  }
  cur = torch::relu(conv_changed(mid_, t.h[next++], cur, &lo, &hi));
  cur = conv_changed(out_, t.h[next++], cur, &lo, &hi);
  *out_lo = lo, *out_hi = hi;
  return cur;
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

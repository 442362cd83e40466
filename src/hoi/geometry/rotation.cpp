// Rotation conversions used by the hand model, the data pipeline and the tokenizer losses: all
// batched over leading dimensions, differentiable, and free of NaN gradients at angles 0 and pi.
#include "hoi/geometry/rotation.h"

#include <initializer_list>
#include <string>
#include <vector>

#include "hoi/core/error.h"

namespace hoi::geometry {
namespace {

using torch::indexing::Ellipsis;
using torch::indexing::Slice;

// Below this squared angle (or squared sine) the Taylor branches take over; their truncation
// error there is ~1e-22, and the exact branches never see the singular point.
constexpr double kSmallSq = 1e-6;

std::string shape_of(const torch::Tensor& x) {
  std::string s = "[";
  for (int64_t i = 0; i < x.dim(); ++i) s += (i ? "," : "") + std::to_string(x.size(i));
  return s + "]";
}

// Throws unless x ends with the dimensions `tail` (a negative entry matches any size).
void check_tail(const torch::Tensor& x, std::vector<int64_t> tail, const char* fn, const char* arg,
                const char* expected) {
  bool ok = x.defined() && x.dim() >= static_cast<int64_t>(tail.size());
  for (size_t i = 0; ok && i < tail.size(); ++i)
    ok = tail[i] < 0 || x.size(x.dim() - static_cast<int64_t>(tail.size()) + static_cast<int64_t>(i)) == tail[i];
  check(ok, std::string("hoi::geometry::") + fn + ": " + arg + " has shape " +
                (x.defined() ? shape_of(x) : "undefined") + ", expected " + expected +
                "; reshape it so the last dimensions match");
}

std::vector<int64_t> leading(const torch::Tensor& x, int64_t tail) {
  auto s = x.sizes().vec();
  s.resize(s.size() - static_cast<size_t>(tail));
  return s;
}

// The leading dimensions of x (all but the last `tail`) followed by `add`.
std::vector<int64_t> leading_with(const torch::Tensor& x, int64_t tail, std::initializer_list<int64_t> add) {
  auto s = leading(x, tail);
  s.insert(s.end(), add);
  return s;
}

torch::Tensor cross3(const torch::Tensor& a, const torch::Tensor& b) {
  auto ac = a.unbind(-1), bc = b.unbind(-1);
  return torch::stack({ac[1] * bc[2] - ac[2] * bc[1], ac[2] * bc[0] - ac[0] * bc[2], ac[0] * bc[1] - ac[1] * bc[0]},
                      -1);
}

torch::Tensor normalize_last(const torch::Tensor& v, double eps = 1e-12) {
  return v / v.norm(2, -1, true).clamp_min(eps);
}

// sqrt(max(x, 0)) whose gradient is 0 (not inf/NaN) where x <= 0.
torch::Tensor sqrt_positive_part(const torch::Tensor& x) {
  auto pos = x > 0;
  return torch::where(pos, torch::sqrt(torch::where(pos, x, torch::ones_like(x))), torch::zeros_like(x));
}

}  // namespace

torch::Tensor axis_angle_to_matrix(const torch::Tensor& aa) {
  check_tail(aa, {3}, "axis_angle_to_matrix", "aa", "[...,3]");
  // R = cos(t) I + (sin t / t) K + ((1 - cos t) / t^2) a a^T with K = [a]x, written with
  // half-angle sines so the last factor keeps full precision for small t.
  auto theta2 = (aa * aa).sum(-1);  // [...]
  auto small = theta2 < kSmallSq;
  auto theta = torch::sqrt(torch::where(small, torch::ones_like(theta2), theta2));
  auto half_sin = torch::sin(theta * 0.5);
  auto A = torch::where(small, 1 - theta2 / 6 + theta2 * theta2 / 120, torch::sin(theta) / theta);
  auto B = torch::where(small, 0.5 - theta2 / 24 + theta2 * theta2 / 720,
                        2 * half_sin * half_sin / theta2.clamp_min(kSmallSq));
  auto c = 1 - B * theta2;  // cos(t)
  auto a = aa.unbind(-1);
  auto zero = torch::zeros_like(a[0]);
  auto K = torch::stack({zero, -a[2], a[1], a[2], zero, -a[0], -a[1], a[0], zero}, -1)
               .reshape(leading_with(aa, 1, {3, 3}));  // [...,3,3]
  auto outer = aa.unsqueeze(-1) * aa.unsqueeze(-2);    // [...,3,3]
  auto eye = torch::eye(3, aa.options());
  return c.unsqueeze(-1).unsqueeze(-1) * eye + A.unsqueeze(-1).unsqueeze(-1) * K +
         B.unsqueeze(-1).unsqueeze(-1) * outer;
}

torch::Tensor quaternion_to_matrix(const torch::Tensor& q) {
  check_tail(q, {4}, "quaternion_to_matrix", "q", "[...,4] as (w,x,y,z)");
  auto c = q.unbind(-1);
  const auto &r = c[0], &i = c[1], &j = c[2], &k = c[3];
  auto two_s = 2.0 / (q * q).sum(-1);  // [...], tolerates non-unit input
  auto m = torch::stack({1 - two_s * (j * j + k * k), two_s * (i * j - k * r), two_s * (i * k + j * r),
                         two_s * (i * j + k * r), 1 - two_s * (i * i + k * k), two_s * (j * k - i * r),
                         two_s * (i * k - j * r), two_s * (j * k + i * r), 1 - two_s * (i * i + j * j)},
                        -1);                     // [...,9]
  return m.reshape(leading_with(q, 1, {3, 3}));  // [...,3,3]
}

torch::Tensor matrix_to_quaternion(const torch::Tensor& R) {
  check_tail(R, {3, 3}, "matrix_to_quaternion", "R", "[...,3,3]");
  auto m = R.flatten(-2).unbind(-1);
  const auto &m00 = m[0], &m01 = m[1], &m02 = m[2], &m10 = m[3], &m11 = m[4], &m12 = m[5], &m20 = m[6], &m21 = m[7],
             &m22 = m[8];
  // |w|,|x|,|y|,|z| times 2 from the diagonal; each row of `cand` is the quaternion computed from
  // one of them, and the largest (best-conditioned) one is chosen (as pytorch3d / Shepperd).
  auto q_abs = sqrt_positive_part(
      torch::stack({1 + m00 + m11 + m22, 1 + m00 - m11 - m22, 1 - m00 + m11 - m22, 1 - m00 - m11 + m22},
                   -1));  // [...,4]
  auto qa = q_abs.unbind(-1);
  auto cand = torch::stack({torch::stack({qa[0] * qa[0], m21 - m12, m02 - m20, m10 - m01}, -1),
                            torch::stack({m21 - m12, qa[1] * qa[1], m10 + m01, m02 + m20}, -1),
                            torch::stack({m02 - m20, m10 + m01, qa[2] * qa[2], m12 + m21}, -1),
                            torch::stack({m10 - m01, m20 + m02, m21 + m12, qa[3] * qa[3]}, -1)},
                           -2);  // [...,4,4]
  cand = cand / (2 * q_abs.clamp_min(0.1)).unsqueeze(-1);
  auto best = q_abs.argmax(-1, true).unsqueeze(-1);  // [...,1,1]
  auto expand_to = cand.sizes().vec();
  expand_to[expand_to.size() - 2] = 1;
  auto q = cand.gather(-2, best.expand(expand_to)).squeeze(-2);  // [...,4]
  q = normalize_last(q);
  auto w = q.index({Ellipsis, Slice(0, 1)});
  return torch::where(w < 0, -q, q);
}

torch::Tensor axis_angle_to_quaternion(const torch::Tensor& aa) {
  check_tail(aa, {3}, "axis_angle_to_quaternion", "aa", "[...,3]");
  auto theta2 = (aa * aa).sum(-1, true);  // [...,1]
  auto small = theta2 < kSmallSq;
  auto theta = torch::sqrt(torch::where(small, torch::ones_like(theta2), theta2));
  auto w = torch::where(small, 1 - theta2 / 8 + theta2 * theta2 / 384, torch::cos(theta * 0.5));
  auto s = torch::where(small, 0.5 - theta2 / 48 + theta2 * theta2 / 3840,
                        torch::sin(theta * 0.5) / theta);  // sin(t/2) / t
  return torch::cat({w, aa * s}, -1);                      // [...,4]
}

torch::Tensor quaternion_to_axis_angle(const torch::Tensor& q) {
  check_tail(q, {4}, "quaternion_to_axis_angle", "q", "[...,4] as (w,x,y,z)");
  // Canonical sign (w >= 0) keeps the angle in [0, pi].
  auto qc = torch::where(q.index({Ellipsis, Slice(0, 1)}) < 0, -q, q);
  auto w = qc.index({Ellipsis, Slice(0, 1)});    // [...,1]
  auto xyz = qc.index({Ellipsis, Slice(1, 4)});  // [...,3]
  auto n2 = (xyz * xyz).sum(-1, true);           // [...,1] = sin^2(t/2) |q|^2
  auto small = n2 < kSmallSq;
  auto n = torch::sqrt(torch::where(small, torch::ones_like(n2), n2));
  auto w_safe = torch::where(small, w, torch::ones_like(w));
  // angle / sin(t/2) = 2 atan2(n, w) / n; near n = 0 it is 2/w (1 - n^2 / (3 w^2)).
  auto small_factor = 2 / w_safe * (1 - n2 / (3 * w_safe * w_safe));
  auto factor = torch::where(small, small_factor, 2 * torch::atan2(n, w) / n);
  return xyz * factor;
}

torch::Tensor matrix_to_axis_angle(const torch::Tensor& R) {
  check_tail(R, {3, 3}, "matrix_to_axis_angle", "R", "[...,3,3]");
  return quaternion_to_axis_angle(matrix_to_quaternion(R));
}

torch::Tensor quaternion_multiply(const torch::Tensor& a, const torch::Tensor& b) {
  check_tail(a, {4}, "quaternion_multiply", "a", "[...,4] as (w,x,y,z)");
  check_tail(b, {4}, "quaternion_multiply", "b", "[...,4] as (w,x,y,z)");
  auto p = a.unbind(-1), q = b.unbind(-1);
  return torch::stack(
      {p[0] * q[0] - p[1] * q[1] - p[2] * q[2] - p[3] * q[3], p[0] * q[1] + p[1] * q[0] + p[2] * q[3] - p[3] * q[2],
       p[0] * q[2] - p[1] * q[3] + p[2] * q[0] + p[3] * q[1], p[0] * q[3] + p[1] * q[2] - p[2] * q[1] + p[3] * q[0]},
      -1);  // [...,4]
}

torch::Tensor matrix_to_rot6d(const torch::Tensor& R) {
  check_tail(R, {3, 3}, "matrix_to_rot6d", "R", "[...,3,3]");
  return R.index({Ellipsis, Slice(), Slice(0, 2)})
      .reshape(leading_with(R, 2, {6}));  // [...,6] = (R00,R01,R10,R11,R20,R21)
}

torch::Tensor rot6d_to_matrix(const torch::Tensor& r6) {
  check_tail(r6, {6}, "rot6d_to_matrix", "r6", "[...,6]");
  auto cols = r6.reshape(leading_with(r6, 1, {3, 2}));  // [...,3,2]
  auto a1 = cols.select(-1, 0);                         // [...,3]
  auto a2 = cols.select(-1, 1);                         // [...,3]
  auto b1 = normalize_last(a1);
  auto b2 = normalize_last(a2 - (b1 * a2).sum(-1, true) * b1);
  auto b3 = cross3(b1, b2);
  return torch::stack({b1, b2, b3}, -1);  // [...,3,3], columns b1 b2 b3
}

torch::Tensor quaternion_slerp(const torch::Tensor& q0, const torch::Tensor& q1, const torch::Tensor& t) {
  check_tail(q0, {4}, "quaternion_slerp", "q0", "[...,4] as (w,x,y,z)");
  check_tail(q1, {4}, "quaternion_slerp", "q1", "[...,4] as (w,x,y,z)");
  auto d = (q0 * q1).sum(-1, true);  // [...,1]
  auto q1s = torch::where(d < 0, -q1, q1);
  d = d.abs().clamp_max(1.0);
  auto tt = t.to(q0.scalar_type()).unsqueeze(-1);  // [...,1] or [1]
  // Nearly identical rotations: lerp then renormalise (the slerp weights are 0/0 there).
  auto near = d > 0.9995;
  auto d_safe = torch::where(near, torch::zeros_like(d), d);
  auto omega = torch::acos(d_safe);
  auto sin_omega = torch::sin(omega);
  auto w0 = torch::where(near, 1 - tt, torch::sin((1 - tt) * omega) / sin_omega);
  auto w1 = torch::where(near, tt, torch::sin(tt * omega) / sin_omega);
  auto q = w0 * q0 + w1 * q1s;
  return torch::where(near, normalize_last(q), q);
}

torch::Tensor matrix_slerp(const torch::Tensor& R0, const torch::Tensor& R1, const torch::Tensor& t) {
  check_tail(R0, {3, 3}, "matrix_slerp", "R0", "[...,3,3]");
  check_tail(R1, {3, 3}, "matrix_slerp", "R1", "[...,3,3]");
  return quaternion_to_matrix(quaternion_slerp(matrix_to_quaternion(R0), matrix_to_quaternion(R1), t));
}

torch::Tensor make_transform(const torch::Tensor& R, const torch::Tensor& t) {
  check_tail(R, {3, 3}, "make_transform", "R", "[...,3,3]");
  check_tail(t, {3}, "make_transform", "t", "[...,3]");
  auto batch = at::infer_size(leading(R, 2), leading(t, 1));
  auto rs = batch, ts = batch;
  rs.insert(rs.end(), {3, 3});
  ts.insert(ts.end(), {3, 1});
  auto top = torch::cat({R.expand(rs), t.unsqueeze(-1).expand(ts)}, -1);  // [...,3,4]
  auto bs = batch;
  bs.insert(bs.end(), {1, 4});
  auto bottom = torch::tensor({0.0, 0.0, 0.0, 1.0}, R.options()).expand(bs);  // [...,1,4]
  return torch::cat({top, bottom}, -2);                                       // [...,4,4]
}

torch::Tensor invert_transform(const torch::Tensor& T) {
  check_tail(T, {4, 4}, "invert_transform", "T", "[...,4,4]");
  auto Rt = T.index({Ellipsis, Slice(0, 3), Slice(0, 3)}).transpose(-1, -2);  // [...,3,3]
  auto t = T.index({Ellipsis, Slice(0, 3), 3});                               // [...,3]
  return make_transform(Rt, -torch::matmul(Rt, t.unsqueeze(-1)).squeeze(-1));
}

torch::Tensor transform_points(const torch::Tensor& R, const torch::Tensor& t, const torch::Tensor& points) {
  check_tail(R, {3, 3}, "transform_points", "R", "[...,3,3]");
  check_tail(t, {3}, "transform_points", "t", "[...,3]");
  check_tail(points, {-1, 3}, "transform_points", "points", "[...,N,3]");
  return torch::matmul(points, R.transpose(-1, -2)) + t.unsqueeze(-2);  // [...,N,3]
}

}  // namespace hoi::geometry

// Checks the geometry module against hand-computed values, round trips, finite differences and
// the primitives' own meshes: rotations, mesh utilities, analytic SDFs, winding numbers, SDF grids.
#include <gtest/gtest.h>

#include <cmath>
#include <functional>

#include "hoi/core/error.h"
#include "hoi/geometry/rotation.h"
#include "hoi/geometry/vec3.h"

namespace hg = hoi::geometry;
using torch::indexing::Ellipsis;
using torch::indexing::Slice;

namespace {

const auto kF64 = torch::TensorOptions().dtype(torch::kFloat64);

double max_abs(const torch::Tensor& a, const torch::Tensor& b) {
  return (a - b).abs().max().item<double>();
}

// Random unit quaternions with w >= 0, [n, 4].
torch::Tensor random_quaternions(int64_t n) {
  auto q = torch::randn({n, 4}, kF64);
  q = q / q.norm(2, -1, true);
  return torch::where(q.index({Slice(), Slice(0, 1)}) < 0, -q, q);
}

// Random axis-angle vectors with angles in [0, max_angle], [n, 3].
torch::Tensor random_axis_angles(int64_t n, double max_angle) {
  auto axis = torch::randn({n, 3}, kF64);
  axis = axis / axis.norm(2, -1, true);
  return axis * torch::rand({n, 1}, kF64) * max_angle;
}

// Largest difference between autograd's gradient of sum(W * f(x)) and central finite differences.
double gradient_error(const std::function<torch::Tensor(const torch::Tensor&)>& f, torch::Tensor x) {
  x = x.clone().requires_grad_(true);
  auto y = f(x);
  auto W = torch::randn(y.sizes(), kF64);
  (y * W).sum().backward();
  auto analytic = x.grad();
  EXPECT_TRUE(torch::isfinite(analytic).all().item<bool>());
  torch::NoGradGuard no_grad;
  auto flat = x.detach().clone().reshape(-1);
  auto numeric = torch::zeros_like(flat);
  const double h = 1e-6;
  for (int64_t i = 0; i < flat.numel(); ++i) {
    auto xp = flat.clone(), xm = flat.clone();
    xp[i] += h;
    xm[i] -= h;
    double fp = (f(xp.view(x.sizes())) * W).sum().item<double>();
    double fm = (f(xm.view(x.sizes())) * W).sum().item<double>();
    numeric[i] = (fp - fm) / (2 * h);
  }
  return max_abs(analytic.reshape(-1), numeric);
}

}  // namespace

// ---- rotations --------------------------------------------------------------------------------

TEST(Rotation, RoundTripsOnRandomRotations) {
  torch::manual_seed(1);
  auto aa = random_axis_angles(1000, M_PI - 1e-3);  // [1000, 3]
  auto R = hg::axis_angle_to_matrix(aa);            // [1000, 3, 3]
  EXPECT_LT(max_abs(hg::matrix_to_axis_angle(R), aa), 1e-5);
  auto q = hg::matrix_to_quaternion(R);  // [1000, 4]
  EXPECT_LT(max_abs(hg::quaternion_to_matrix(q), R), 1e-5);
  EXPECT_LT(max_abs(hg::axis_angle_to_quaternion(aa), q), 1e-5);
  EXPECT_LT(max_abs(hg::quaternion_to_axis_angle(q), aa), 1e-5);
  EXPECT_LT(max_abs(hg::rot6d_to_matrix(hg::matrix_to_rot6d(R)), R), 1e-5);

  auto qr = random_quaternions(1000);
  EXPECT_LT(max_abs(hg::matrix_to_quaternion(hg::quaternion_to_matrix(qr)), qr), 1e-5);
  EXPECT_LT(max_abs(hg::axis_angle_to_quaternion(hg::quaternion_to_axis_angle(qr)), qr), 1e-5);
  // Rodrigues agrees with the float reference in vec3.h.
  hg::Mat3f Rref = hg::rotation_about({1, 2, 3}, 0.7f);
  auto axis = torch::tensor({1.0, 2.0, 3.0}, kF64);
  auto Rt = hg::axis_angle_to_matrix(axis / axis.norm() * 0.7);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_NEAR(Rt[i][j].item<double>(), Rref.m[i][j], 1e-6);
}

TEST(Rotation, BatchedOverLeadingDimsAndFloat32) {
  torch::manual_seed(2);
  auto aa = random_axis_angles(24, 3.0).to(torch::kFloat32).reshape({2, 3, 4, 3});
  auto R = hg::axis_angle_to_matrix(aa);
  EXPECT_EQ(R.sizes(), (std::vector<int64_t>{2, 3, 4, 3, 3}));
  EXPECT_EQ(R.scalar_type(), torch::kFloat32);
  EXPECT_EQ(hg::matrix_to_rot6d(R).sizes(), (std::vector<int64_t>{2, 3, 4, 6}));
  EXPECT_LT(max_abs(hg::matrix_to_axis_angle(R), aa), 1e-4);
  auto single = hg::axis_angle_to_matrix(torch::tensor({0.0f, 0.0f, 1.0f}));
  EXPECT_EQ(single.sizes(), (std::vector<int64_t>{3, 3}));
  EXPECT_EQ(hg::matrix_to_quaternion(single).sizes(), (std::vector<int64_t>{4}));
}

TEST(Rotation, Rot6dLayoutIsFirstTwoColumnsRowByRow) {
  // Rotation about z by 90 degrees: x -> y, y -> -x.
  auto R = hg::axis_angle_to_matrix(torch::tensor({0.0, 0.0, M_PI / 2}, kF64));
  auto expected_R = torch::tensor({0.0, -1.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 1.0}, kF64).view({3, 3});
  EXPECT_LT(max_abs(R, expected_R), 1e-12);
  auto r6 = hg::matrix_to_rot6d(R);
  // (R00, R01, R10, R11, R20, R21)
  EXPECT_LT(max_abs(r6, torch::tensor({0.0, -1.0, 1.0, 0.0, 0.0, 0.0}, kF64)), 1e-12);
  EXPECT_LT(max_abs(hg::rot6d_to_matrix(r6), expected_R), 1e-12);
  // A generic matrix: the layout is independent of orthogonality.
  auto M = torch::arange(9, kF64).view({3, 3});
  EXPECT_EQ(max_abs(hg::matrix_to_rot6d(M), torch::tensor({0.0, 1.0, 3.0, 4.0, 6.0, 7.0}, kF64)), 0);
}

TEST(Rotation, Rot6dToMatrixIsOrthonormalGramSchmidt) {
  torch::manual_seed(3);
  auto r6 = torch::randn({256, 6}, kF64) * 3;
  auto R = hg::rot6d_to_matrix(r6);  // [256, 3, 3]
  auto eye = torch::eye(3, kF64).expand({256, 3, 3});
  EXPECT_LT(max_abs(torch::matmul(R, R.transpose(1, 2)), eye), 1e-12);
  EXPECT_LT(max_abs(torch::linalg_det(R), torch::ones({256}, kF64)), 1e-12);
  // Column 0 is along the first 6D column, column 1 lies in the plane of both.
  auto a1 = r6.view({256, 3, 2}).select(-1, 0);
  auto a2 = r6.view({256, 3, 2}).select(-1, 1);
  EXPECT_LT(max_abs(R.select(-1, 0), a1 / a1.norm(2, -1, true)), 1e-12);
  auto n = torch::linalg_cross(a1, a2, -1);
  EXPECT_LT((R.select(-1, 1) * n).sum(-1).abs().max().item<double>(), 1e-9);
  EXPECT_GT((R.select(-1, 1) * a2).sum(-1).min().item<double>(), 0);
}

TEST(Rotation, GradientsMatchFiniteDifferences) {
  torch::manual_seed(4);
  EXPECT_LT(gradient_error(hg::rot6d_to_matrix, torch::randn({4, 6}, kF64)), 1e-6);
  EXPECT_LT(gradient_error(hg::axis_angle_to_matrix, random_axis_angles(4, 3.0)), 1e-6);
  EXPECT_LT(gradient_error(hg::axis_angle_to_quaternion, random_axis_angles(4, 3.0)), 1e-6);
  EXPECT_LT(gradient_error(hg::quaternion_to_axis_angle, random_quaternions(4)), 1e-6);
  EXPECT_LT(gradient_error(hg::quaternion_to_matrix, random_quaternions(4)), 1e-6);
  auto R = hg::axis_angle_to_matrix(random_axis_angles(4, 3.0));
  EXPECT_LT(gradient_error(hg::matrix_to_quaternion, R), 1e-6);
  EXPECT_LT(gradient_error(hg::matrix_to_axis_angle, R), 1e-6);
  // Near zero the Taylor branches are used; their gradients must still be right.
  EXPECT_LT(gradient_error(hg::axis_angle_to_matrix, random_axis_angles(4, 1e-4)), 1e-6);
  EXPECT_LT(gradient_error(hg::axis_angle_to_quaternion, random_axis_angles(4, 1e-4)), 1e-6);
}

TEST(Rotation, FiniteGradientsAtZeroAndPi) {
  // dR/da at a = 0 is the skew generator: d sum(W * R) / d a_x = W21 - W12, etc.
  auto W = torch::randn({3, 3}, kF64);
  auto aa = torch::zeros({3}, kF64).requires_grad_(true);
  (hg::axis_angle_to_matrix(aa) * W).sum().backward();
  auto g = aa.grad();
  auto expected = torch::stack({W[2][1] - W[1][2], W[0][2] - W[2][0], W[1][0] - W[0][1]});
  EXPECT_LT(max_abs(g, expected), 1e-12);

  auto z = torch::zeros({2, 3}, kF64).requires_grad_(true);
  hg::axis_angle_to_quaternion(z).sum().backward();
  EXPECT_TRUE(torch::isfinite(z.grad()).all().item<bool>());
  auto I = torch::eye(3, kF64).requires_grad_(true);
  hg::matrix_to_axis_angle(I).sum().backward();
  EXPECT_TRUE(torch::isfinite(I.grad()).all().item<bool>());

  // Half turns: the angle is pi and the axis is recovered up to sign.
  auto axis = torch::tensor({0.3, -0.5, 0.8}, kF64);
  axis = axis / axis.norm();
  for (double angle : {M_PI, M_PI - 1e-7}) {
    auto Rpi = hg::axis_angle_to_matrix(axis * angle).requires_grad_(true);
    auto back = hg::matrix_to_axis_angle(Rpi);
    EXPECT_NEAR(back.norm().item<double>(), angle, 1e-6);
    EXPECT_NEAR((back / back.norm() * axis).sum().abs().item<double>(), 1.0, 1e-9);
    EXPECT_LT(max_abs(hg::axis_angle_to_matrix(back), Rpi), 1e-9);
    back.sum().backward();
    EXPECT_TRUE(torch::isfinite(Rpi.grad()).all().item<bool>());
  }
}

TEST(Rotation, QuaternionMultiplyComposesMatrices) {
  torch::manual_seed(5);
  auto a = random_quaternions(16), b = random_quaternions(16);
  auto lhs = hg::quaternion_to_matrix(hg::quaternion_multiply(a, b));
  auto rhs = torch::matmul(hg::quaternion_to_matrix(a), hg::quaternion_to_matrix(b));
  EXPECT_LT(max_abs(lhs, rhs), 1e-12);
}

TEST(Rotation, SlerpEndpointsMidpointAndShortestArc) {
  auto q0 = hg::axis_angle_to_quaternion(torch::tensor({0.0, 0.0, 0.0}, kF64));
  auto q1 = hg::axis_angle_to_quaternion(torch::tensor({0.0, 0.0, 2.0}, kF64));
  EXPECT_LT(max_abs(hg::quaternion_slerp(q0, q1, torch::tensor(0.0, kF64)), q0), 1e-12);
  EXPECT_LT(max_abs(hg::quaternion_slerp(q0, q1, torch::tensor(1.0, kF64)), q1), 1e-12);
  auto mid = hg::quaternion_slerp(q0, q1, torch::tensor(0.5, kF64));
  EXPECT_LT(max_abs(hg::quaternion_to_axis_angle(mid), torch::tensor({0.0, 0.0, 1.0}, kF64)), 1e-12);
  // -q1 is the same rotation: slerp takes the short way and lands on the same midpoint rotation.
  auto mid_neg = hg::quaternion_slerp(q0, -q1, torch::tensor(0.5, kF64));
  EXPECT_LT(max_abs(hg::quaternion_to_matrix(mid_neg), hg::quaternion_to_matrix(mid)), 1e-12);
  // t per batch element.
  auto ts = torch::tensor({0.0, 0.25, 1.0}, kF64);
  auto batch = hg::quaternion_slerp(q0.expand({3, 4}), q1.expand({3, 4}), ts);
  auto angles = hg::quaternion_to_axis_angle(batch).select(-1, 2);
  EXPECT_LT(max_abs(angles, torch::tensor({0.0, 0.5, 2.0}, kF64)), 1e-12);
  // Nearly identical rotations: unit, finite, between the two.
  auto q2 = hg::axis_angle_to_quaternion(torch::tensor({0.0, 0.0, 1e-8}, kF64));
  auto near = hg::quaternion_slerp(q0, q2, torch::tensor(0.5, kF64));
  EXPECT_NEAR(near.norm().item<double>(), 1.0, 1e-12);
  EXPECT_NEAR(hg::quaternion_to_axis_angle(near)[2].item<double>(), 5e-9, 1e-12);
  // Matrix slerp.
  auto R0 = hg::axis_angle_to_matrix(torch::tensor({0.0, 1.0, 0.0}, kF64));
  auto R1 = hg::axis_angle_to_matrix(torch::tensor({0.0, 2.0, 0.0}, kF64));
  auto Rm = hg::matrix_slerp(R0, R1, torch::tensor(0.5, kF64));
  EXPECT_LT(max_abs(Rm, hg::axis_angle_to_matrix(torch::tensor({0.0, 1.5, 0.0}, kF64))), 1e-12);
}

TEST(Rotation, TransformsInvertAndApply) {
  torch::manual_seed(6);
  auto R = hg::axis_angle_to_matrix(random_axis_angles(8, 3.0));  // [8, 3, 3]
  auto t = torch::randn({8, 3}, kF64);
  auto T = hg::make_transform(R, t);  // [8, 4, 4]
  EXPECT_EQ(T.sizes(), (std::vector<int64_t>{8, 4, 4}));
  EXPECT_LT(max_abs(torch::matmul(T, hg::invert_transform(T)), torch::eye(4, kF64).expand({8, 4, 4})),
            1e-12);
  auto p = torch::randn({8, 5, 3}, kF64);
  auto moved = hg::transform_points(R, t, p);  // [8, 5, 3]
  auto expected = torch::matmul(R, p.transpose(1, 2)).transpose(1, 2) + t.unsqueeze(1);
  EXPECT_LT(max_abs(moved, expected), 1e-12);
  auto Ti = hg::invert_transform(T);
  auto back = hg::transform_points(Ti.index({Ellipsis, Slice(0, 3), Slice(0, 3)}),
                                   Ti.index({Ellipsis, Slice(0, 3), 3}), moved);
  EXPECT_LT(max_abs(back, p), 1e-12);
  // One rotation broadcast against a batch of translations.
  EXPECT_EQ(hg::make_transform(R[0], t).sizes(), (std::vector<int64_t>{8, 4, 4}));
}

TEST(Rotation, WrongShapesThrowHoiError) {
  EXPECT_THROW(hg::axis_angle_to_matrix(torch::zeros({4, 4})), hoi::Error);
  EXPECT_THROW(hg::rot6d_to_matrix(torch::zeros({5})), hoi::Error);
  EXPECT_THROW(hg::matrix_to_quaternion(torch::zeros({3, 4})), hoi::Error);
  EXPECT_THROW(hg::transform_points(torch::eye(3), torch::zeros({3}), torch::zeros({3})), hoi::Error);
  try {
    hg::quaternion_to_matrix(torch::zeros({2, 3}));
    FAIL();
  } catch (const hoi::Error& e) {
    EXPECT_NE(std::string(e.what()).find("quaternion_to_matrix"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("[2,3]"), std::string::npos);
  }
}

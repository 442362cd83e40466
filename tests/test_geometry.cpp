// Checks the geometry module against hand-computed values, round trips, finite differences and
// the primitives' own meshes: rotations, mesh utilities, analytic SDFs, winding numbers, SDF grids.
#include <gtest/gtest.h>

#include <algorithm>
#include <cmath>
#include <functional>
#include <map>
#include <random>
#include <utility>

#include "hoi/core/error.h"
#include "hoi/geometry/mesh.h"
#include "hoi/geometry/rigid.h"
#include "hoi/geometry/rotation.h"
#include "hoi/geometry/sdf.h"

namespace hg = hoi::geometry;
using torch::indexing::Ellipsis;
using torch::indexing::Slice;

namespace {

const auto kF64 = torch::TensorOptions().dtype(torch::kFloat64);

double max_abs(const torch::Tensor& a, const torch::Tensor& b) { return (a - b).abs().max().item<double>(); }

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

// Every directed edge appears once and its reverse once: closed, consistently wound, manifold.
bool closed_and_consistent(const hg::TriMesh& m) {
  std::map<std::pair<int32_t, int32_t>, int> edges;
  for (const auto& f : m.faces)
    for (int k = 0; k < 3; ++k) ++edges[{f[k], f[(k + 1) % 3]}];
  for (const auto& [e, count] : edges) {
    auto rev = edges.find({e.second, e.first});
    if (count != 1 || rev == edges.end() || rev->second != 1) return false;
  }
  return true;
}

// Signed volume by the divergence theorem: positive for outward winding.
double signed_volume(const hg::TriMesh& m) {
  double v = 0;
  for (const auto& f : m.faces) v += hg::dot(m.vertices[f[0]], hg::cross(m.vertices[f[1]], m.vertices[f[2]])) / 6.0;
  return v;
}

std::vector<hg::Vec3f> random_points(int n, float lo, float hi, uint64_t seed) {
  std::mt19937 rng(static_cast<uint32_t>(seed));
  std::vector<hg::Vec3f> pts(n);
  for (auto& p : pts)
    for (int a = 0; a < 3; ++a) p[a] = lo + (hi - lo) * static_cast<float>(rng() >> 8) / 16777216.f;
  return pts;
}

torch::Tensor to_tensor(const std::vector<hg::Vec3f>& pts) {
  auto t = torch::empty({static_cast<int64_t>(pts.size()), 3});  // [N, 3]
  for (size_t i = 0; i < pts.size(); ++i)
    for (int a = 0; a < 3; ++a) t[i][a] = pts[i][a];
  return t;
}

float min_pairwise_distance(const std::vector<hg::Vec3f>& pts) {
  float best = INFINITY;
  for (size_t i = 0; i < pts.size(); ++i)
    for (size_t j = i + 1; j < pts.size(); ++j) best = std::min(best, hg::norm(pts[i] - pts[j]));
  return best;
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
  // Rodrigues agrees with the float reference in rigid.h.
  hg::Mat3f Rref = hg::rotation_about(hg::Vec3f{1, 2, 3}, 0.7f);
  auto axis = torch::tensor({1.0, 2.0, 3.0}, kF64);
  auto Rt = hg::axis_angle_to_matrix(axis / axis.norm() * 0.7);
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_NEAR(Rt[i][j].item<double>(), Rref.m[i][j], 1e-6);
}

// The plain-number rigid maths (rigid.h) agree with the batched tensor ops, for both scalars.
TEST(Rigid, QuaternionsAndSlerpAgreeWithTheTensorOps) {
  auto to_tensor = [](const hg::Mat3d& m) {
    auto t = torch::empty({3, 3}, kF64);
    for (int i = 0; i < 9; ++i) t.data_ptr<double>()[i] = m.m[i / 3][i % 3];
    return t;
  };
  const hg::Mat3d A = hg::rotation_about(hg::Vec3d{1, 2, 3}, 0.7);
  const hg::Mat3d B = hg::rotation_about(hg::Vec3d{-2, 0.5, 1}, 2.9);  // an angle past pi/2 from A
  // Matrix -> quaternion -> matrix, through each of Shepperd's branches (traces above and below 0).
  for (const auto& R :
       {A, B, hg::rotation_about(hg::Vec3d{0, 1, 0}, 3.0), hg::rotation_about(hg::Vec3d{0, 0, 1}, 3.1)}) {
    const auto back = hg::matrix_from_quat(hg::quat_from_matrix(R));
    EXPECT_LT(max_abs(to_tensor(back), to_tensor(R)), 1e-12);
  }
  for (double s : {0.0, 0.25, 0.5, 1.0}) {
    const auto mine = to_tensor(hg::slerp(A, B, s));
    const auto ref = hg::matrix_slerp(to_tensor(A), to_tensor(B), torch::tensor(s, kF64));
    EXPECT_LT(max_abs(mine, ref), 1e-9) << s;
  }
  EXPECT_NEAR(hg::angle_between(A, hg::slerp(A, B, 0.5)), 0.5 * hg::angle_between(A, B), 1e-9);
  // The float instantiation gives the same rotation to float precision.
  const hg::Mat3f Af = hg::mat_cast<float>(A), Bf = hg::mat_cast<float>(B);
  const auto half_f = hg::mat_cast<double>(hg::slerp(Af, Bf, 0.5f));
  EXPECT_LT(max_abs(to_tensor(half_f), to_tensor(hg::slerp(A, B, 0.5))), 1e-5);
  // direction() never fails: +z for a zero vector; normalized() keeps zero.
  EXPECT_DOUBLE_EQ(hg::direction(hg::Vec3d{0, 0, 0}).z, 1.0);
  EXPECT_DOUBLE_EQ(hg::norm(hg::normalized(hg::Vec3d{0, 0, 0})), 0.0);
  EXPECT_NEAR(hg::norm(hg::direction(hg::Vec3d{3, -4, 12})), 1.0, 1e-15);
  const auto cols = hg::from_columns(hg::Vec3d{0, -1, 0}, hg::Vec3d{0, 0, 1}, hg::Vec3d{-1, 0, 0});
  EXPECT_EQ((cols * hg::Vec3d{1, 0, 0}).y, -1.0);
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
  EXPECT_LT(max_abs(torch::matmul(T, hg::invert_transform(T)), torch::eye(4, kF64).expand({8, 4, 4})), 1e-12);
  auto p = torch::randn({8, 5, 3}, kF64);
  auto moved = hg::transform_points(R, t, p);  // [8, 5, 3]
  auto expected = torch::matmul(R, p.transpose(1, 2)).transpose(1, 2) + t.unsqueeze(1);
  EXPECT_LT(max_abs(moved, expected), 1e-12);
  auto Ti = hg::invert_transform(T);
  auto back =
      hg::transform_points(Ti.index({Ellipsis, Slice(0, 3), Slice(0, 3)}), Ti.index({Ellipsis, Slice(0, 3), 3}), moved);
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

// ---- meshes -----------------------------------------------------------------------------------

TEST(Mesh, PrimitivesAreClosedOutwardAndHaveTheRightVolume) {
  const double pi = M_PI;
  struct Case {
    const char* name;
    hg::TriMesh mesh;
    double volume, tolerance;
  };
  std::vector<Case> cases = {
      {"box", hg::make_box({0.2f, 0.3f, 0.5f}), 0.2 * 0.3 * 0.5, 1e-6},
      {"sphere", hg::make_uv_sphere(0.5f, 24, 48), 4.0 / 3 * pi * 0.125, 0.02},
      {"ellipsoid", hg::make_ellipsoid({0.1f, 0.2f, 0.3f}, 24, 48), 4.0 / 3 * pi * 0.006, 0.02},
      {"cylinder", hg::make_cylinder(0.1f, 0.4f, 64), pi * 0.01 * 0.4, 0.01},
      {"capsule", hg::make_capsule(0.1f, 0.5f, 12, 48), pi * 0.01 * 0.3 + 4.0 / 3 * pi * 1e-3, 0.02},
      {"capsule as sphere", hg::make_capsule(0.1f, 0.2f, 12, 48), 4.0 / 3 * pi * 1e-3, 0.02},
      {"torus", hg::make_torus(0.3f, 0.1f, 64, 32), 2 * pi * pi * 0.3 * 0.01, 0.02},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    EXPECT_NO_THROW(hg::validate(c.mesh, c.name));
    EXPECT_TRUE(closed_and_consistent(c.mesh));
    const double v = signed_volume(c.mesh);
    EXPECT_GT(v, 0);
    EXPECT_NEAR(v / c.volume, 1.0, c.tolerance);
  }
  auto box = hg::make_box({0.2f, 0.3f, 0.5f});
  EXPECT_EQ(box.vertices.size(), 8u);
  EXPECT_EQ(box.faces.size(), 12u);
  EXPECT_NEAR(hg::surface_area(box), 2 * (0.06 + 0.15 + 0.1), 1e-6);
  // Poles are single vertices: rings-1 latitude circles plus two.
  EXPECT_EQ(hg::make_uv_sphere(1, 8, 16).vertices.size(), 7u * 16 + 2);
  // Capsule: total length along z includes the caps.
  auto cap = hg::bounds(hg::make_capsule(0.1f, 0.5f, 6, 16).vertices);
  EXPECT_NEAR(cap.lo.z, -0.25f, 1e-6);
  EXPECT_NEAR(cap.hi.z, 0.25f, 1e-6);
  // Face normals of convex primitives point away from the centre.
  auto cyl = hg::make_cylinder(0.1f, 0.4f, 16);
  auto normals = hg::face_normals(cyl);
  for (size_t f = 0; f < cyl.faces.size(); ++f) {
    auto c = (cyl.vertices[cyl.faces[f][0]] + cyl.vertices[cyl.faces[f][1]] + cyl.vertices[cyl.faces[f][2]]) / 3.f;
    EXPECT_GT(hg::dot(c, normals[f]), 0);
  }
}

TEST(Mesh, BadParametersAndMeshesThrow) {
  EXPECT_THROW(hg::make_box({0, 1, 1}), hoi::Error);
  EXPECT_THROW(hg::make_uv_sphere(1, 1, 8), hoi::Error);
  EXPECT_THROW(hg::make_capsule(0.2f, 0.3f, 4, 8), hoi::Error);
  EXPECT_THROW(hg::make_torus(0.1f, 0.2f, 8, 8), hoi::Error);
  auto box = hg::make_box({1, 1, 1});
  box.faces[3][1] = 8;
  try {
    hg::validate(box, "mug.obj");
    FAIL();
  } catch (const hoi::Error& e) {
    EXPECT_NE(std::string(e.what()).find("mug.obj"), std::string::npos);
    EXPECT_NE(std::string(e.what()).find("face 3"), std::string::npos);
  }
  auto nan_box = hg::make_box({1, 1, 1});
  nan_box.vertices[2].y = NAN;
  EXPECT_THROW(hg::validate(nan_box, "box"), hoi::Error);
  EXPECT_THROW(hg::bounds({}), hoi::Error);
  EXPECT_THROW(hg::farthest_point_sampling({{0, 0, 0}}, 2), hoi::Error);
}

TEST(Mesh, VertexNormalsOfSpherePointOutward) {
  auto sphere = hg::make_uv_sphere(0.3f, 12, 24);
  auto n = hg::vertex_normals(sphere);
  ASSERT_EQ(n.size(), sphere.vertices.size());
  for (size_t i = 0; i < n.size(); ++i) {
    EXPECT_NEAR(hg::norm(n[i]), 1.f, 1e-5);
    EXPECT_GT(hg::dot(n[i], hg::normalized(sphere.vertices[i])), 0.99f);
  }
}

TEST(Mesh, TransformScaleMergeKeepOrientation) {
  auto box = hg::make_box({1, 2, 3});
  hg::Mat3f R = hg::rotation_about(hg::Vec3f{1, 1, 0}, 0.8f);
  auto moved = hg::transformed(box, R, {1, 2, 3});
  EXPECT_NEAR(hg::surface_area(moved), hg::surface_area(box), 1e-4);
  auto c = hg::bounds(moved.vertices).center();
  EXPECT_NEAR(c.x, 1, 1e-5);
  EXPECT_NEAR(c.z, 3, 1e-5);
  // A mirroring scale flips the faces back so they stay outward.
  auto mirrored = hg::scaled(box, {-2, 1, 1});
  EXPECT_NEAR(signed_volume(mirrored), 12.0, 1e-4);
  EXPECT_TRUE(closed_and_consistent(mirrored));
  auto both = hg::merged({box, hg::transformed(box, hg::Mat3f{}, {5, 0, 0})});
  EXPECT_EQ(both.vertices.size(), 16u);
  EXPECT_EQ(both.faces.size(), 24u);
  EXPECT_NEAR(signed_volume(both), 12.0, 1e-4);
  EXPECT_NO_THROW(hg::validate(both, "merged"));
}

TEST(Mesh, SurfaceSamplesLieOnTheMeshAndAreReproducible) {
  auto torus = hg::make_torus(0.3f, 0.1f, 24, 12);
  auto s = hg::sample_surface(torus, 400, 7);
  ASSERT_EQ(s.points.size(), 400u);
  auto fn = hg::face_normals(torus);
  for (size_t i = 0; i < s.points.size(); ++i) {
    EXPECT_LT(hg::unsigned_distance(torus, s.points[i]), 1e-5f);
    const auto& f = torus.faces[s.face[i]];
    EXPECT_LT(hg::norm(s.normals[i] - fn[s.face[i]]), 1e-6f);
    // On the sampled triangle itself.
    hg::TriMesh tri{{torus.vertices[f[0]], torus.vertices[f[1]], torus.vertices[f[2]]}, {{0, 1, 2}}};
    EXPECT_LT(hg::unsigned_distance(tri, s.points[i]), 1e-5f);
  }
  auto again = hg::sample_surface(torus, 400, 7);
  auto other = hg::sample_surface(torus, 400, 8);
  int same = 0, differ = 0;
  for (size_t i = 0; i < 400; ++i) {
    same += hg::norm(s.points[i] - again.points[i]) == 0;
    differ += hg::norm(s.points[i] - other.points[i]) > 0;
  }
  EXPECT_EQ(same, 400);
  EXPECT_GT(differ, 390);
}

TEST(Mesh, SurfaceSamplingIsAreaWeighted) {
  // Faces +-x have area 1, +-y and +-z area 4: 2/18 of the samples land on the x faces.
  auto box = hg::make_box({4, 1, 1});
  const int n = 36000;
  auto s = hg::sample_surface(box, n, 3);
  int on_x = 0, on_y = 0;
  for (const auto& nrm : s.normals) {
    on_x += std::fabs(nrm.x) > 0.5f;
    on_y += std::fabs(nrm.y) > 0.5f;
  }
  EXPECT_NEAR(on_x / double(n), 2.0 / 18, 0.01);
  EXPECT_NEAR(on_y / double(n), 8.0 / 18, 0.01);
  // Uniform inside a face: the +z face's samples split evenly between its halves in x.
  int left = 0, top = 0;
  for (const auto& p : s.points)
    if (p.z > 0.499f) {
      ++top;
      left += p.x < 0;
    }
  EXPECT_NEAR(left / double(top), 0.5, 0.03);
}

TEST(Mesh, FarthestPointSamplingSpreadsPoints) {
  auto pts = random_points(2000, -1, 1, 11);
  const int k = 32;
  auto idx = hg::farthest_point_sampling(pts, k, 5);
  ASSERT_EQ(idx.size(), size_t(k));
  EXPECT_EQ(idx[0], 5);
  std::vector<int32_t> sorted = idx;
  std::sort(sorted.begin(), sorted.end());
  EXPECT_EQ(std::unique(sorted.begin(), sorted.end()), sorted.end());
  std::vector<hg::Vec3f> chosen, first;
  for (int i = 0; i < k; ++i) {
    chosen.push_back(pts[idx[i]]);
    first.push_back(pts[i]);
  }
  EXPECT_GT(min_pairwise_distance(chosen), 2 * min_pairwise_distance(first));
  EXPECT_GT(min_pairwise_distance(chosen), 0.4f);
  // The second pick is the point farthest from the start.
  float far = 0;
  for (const auto& p : pts) far = std::max(far, hg::norm(p - pts[5]));
  EXPECT_FLOAT_EQ(hg::norm(pts[idx[1]] - pts[5]), far);
}

// ---- signed distances -------------------------------------------------------------------------

TEST(Sdf, AnalyticValuesAtKnownPoints) {
  const hg::Vec3f box{2, 4, 6};
  EXPECT_FLOAT_EQ(hg::sdf_box(hg::Vec3f{0, 0, 0}, box), -1);
  EXPECT_FLOAT_EQ(hg::sdf_box(hg::Vec3f{3, 0, 0}, box), 2);
  EXPECT_FLOAT_EQ(hg::sdf_box(hg::Vec3f{0, 1.5f, 0}, box), -0.5f);
  EXPECT_FLOAT_EQ(hg::sdf_box(hg::Vec3f{2, 3, 4}, box), std::sqrt(3.f));
  EXPECT_FLOAT_EQ(hg::sdf_sphere(hg::Vec3f{0, 0, 0}, 1), -1);
  EXPECT_FLOAT_EQ(hg::sdf_sphere(hg::Vec3f{0, 2, 0}, 1), 1);
  EXPECT_FLOAT_EQ(hg::sdf_cylinder(hg::Vec3f{0, 0, 0}, 1, 4), -1);
  EXPECT_FLOAT_EQ(hg::sdf_cylinder(hg::Vec3f{0, 0, 3}, 1, 4), 1);
  EXPECT_FLOAT_EQ(hg::sdf_cylinder(hg::Vec3f{0, 3, 0}, 1, 4), 2);
  EXPECT_FLOAT_EQ(hg::sdf_cylinder(hg::Vec3f{2, 0, 3}, 1, 4), std::sqrt(2.f));
  EXPECT_FLOAT_EQ(hg::sdf_capsule(hg::Vec3f{0, 0, 0}, 0.5f, 3), -0.5f);
  EXPECT_FLOAT_EQ(hg::sdf_capsule(hg::Vec3f{0, 0, 2.5f}, 0.5f, 3), 1);
  EXPECT_FLOAT_EQ(hg::sdf_capsule(hg::Vec3f{1, 0, 0.9f}, 0.5f, 3), 0.5f);
  EXPECT_FLOAT_EQ(hg::sdf_torus(hg::Vec3f{2, 0, 0}, 2, 0.5f), -0.5f);
  EXPECT_FLOAT_EQ(hg::sdf_torus(hg::Vec3f{0, 0, 0}, 2, 0.5f), 1.5f);
  EXPECT_FLOAT_EQ(hg::sdf_torus(hg::Vec3f{0, 2, 1}, 2, 0.5f), 0.5f);
}

TEST(Sdf, TensorAndScalarVersionsAgreeAndAreDifferentiable) {
  auto pts = random_points(300, -0.6f, 0.6f, 4);
  pts.push_back({0, 0, 0});                      // the singular point of every norm
  auto P = to_tensor(pts).requires_grad_(true);  // [301, 3]
  const hg::Vec3f size{0.3f, 0.4f, 0.5f};
  std::vector<std::pair<torch::Tensor, std::function<float(const hg::Vec3f&)>>> cases = {
      {hg::sdf_box(P, size), [&](const hg::Vec3f& p) { return hg::sdf_box(p, size); }},
      {hg::sdf_sphere(P, 0.3f), [](const hg::Vec3f& p) { return hg::sdf_sphere(p, 0.3f); }},
      {hg::sdf_cylinder(P, 0.2f, 0.5f), [](const hg::Vec3f& p) { return hg::sdf_cylinder(p, 0.2f, 0.5f); }},
      {hg::sdf_capsule(P, 0.1f, 0.6f), [](const hg::Vec3f& p) { return hg::sdf_capsule(p, 0.1f, 0.6f); }},
      {hg::sdf_torus(P, 0.3f, 0.1f), [](const hg::Vec3f& p) { return hg::sdf_torus(p, 0.3f, 0.1f); }},
  };
  for (auto& [t, scalar] : cases) {
    ASSERT_EQ(t.sizes(), (std::vector<int64_t>{301}));
    for (size_t i = 0; i < pts.size(); ++i) EXPECT_NEAR(t[i].item<float>(), scalar(pts[i]), 1e-5);
    P.mutable_grad() = torch::Tensor();
    t.sum().backward();
    auto g = P.grad();
    EXPECT_TRUE(torch::isfinite(g).all().item<bool>());
    // An SDF has unit gradient almost everywhere (the last point, the origin, may be a kink).
    auto gn = g.index({Slice(0, 300)}).norm(2, -1);
    EXPECT_LT((gn - 1).abs().max().item<float>(), 1e-4);
  }
  EXPECT_THROW(hg::sdf_sphere(torch::zeros({4, 2}), 1), hoi::Error);
}

TEST(Sdf, AnalyticSdfsVanishOnThePrimitiveMeshes) {
  struct Case {
    const char* name;
    hg::TriMesh mesh;
    std::function<float(const hg::Vec3f&)> sdf;
    float tessellation;  // bound on the sagitta between faces and the true surface
  };
  std::vector<Case> cases = {
      {"box", hg::make_box({0.2f, 0.3f, 0.5f}),
       [](const hg::Vec3f& p) {
         return hg::sdf_box(p, {0.2f, 0.3f, 0.5f});
       },
       1e-6f},
      {"sphere", hg::make_uv_sphere(0.5f, 16, 32), [](const hg::Vec3f& p) { return hg::sdf_sphere(p, 0.5f); }, 0.02f},
      {"cylinder", hg::make_cylinder(0.1f, 0.4f, 32),
       [](const hg::Vec3f& p) { return hg::sdf_cylinder(p, 0.1f, 0.4f); }, 0.002f},
      {"capsule", hg::make_capsule(0.1f, 0.5f, 8, 32),
       [](const hg::Vec3f& p) { return hg::sdf_capsule(p, 0.1f, 0.5f); }, 0.003f},
      {"torus", hg::make_torus(0.3f, 0.1f, 48, 24), [](const hg::Vec3f& p) { return hg::sdf_torus(p, 0.3f, 0.1f); },
       0.004f},
  };
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    for (const auto& v : c.mesh.vertices) EXPECT_LT(std::fabs(c.sdf(v)), 1e-6f);
    // Samples on the faces lie on or just inside the convex-side surface.
    for (const auto& p : hg::sample_surface(c.mesh, 200, 1).points) EXPECT_LT(std::fabs(c.sdf(p)), c.tessellation);
  }
}

TEST(Sdf, WindingNumbersOfClosedMeshes) {
  auto sphere = hg::make_uv_sphere(0.5f, 16, 32);
  auto box = hg::make_box({1, 2, 3});
  for (const auto& p : std::vector<hg::Vec3f>{{0, 0, 0}, {0.3f, 0.1f, -0.2f}, {0, 0, 0.45f}})
    EXPECT_NEAR(hg::winding_number(sphere, p), 1.0, 1e-6);
  for (const auto& p : std::vector<hg::Vec3f>{{0.6f, 0, 0}, {2, 3, 4}, {0, 0, -0.55f}})
    EXPECT_NEAR(hg::winding_number(sphere, p), 0.0, 1e-6);
  EXPECT_NEAR(hg::winding_number(box, {0.4f, 0.9f, 1.4f}), 1.0, 1e-6);
  EXPECT_NEAR(hg::winding_number(box, {0.6f, 0, 0}), 0.0, 1e-6);
  // On a face: half.
  EXPECT_NEAR(hg::winding_number(box, {0.5f, 0.2f, 0.3f}), 0.5, 1e-6);
  auto pts = random_points(500, -1, 1, 9);
  auto w = hg::winding_numbers(sphere, pts);
  ASSERT_EQ(w.size(), pts.size());
  for (size_t i = 0; i < pts.size(); ++i) {
    EXPECT_NEAR(w[i], hg::winding_number(sphere, pts[i]), 1e-6);
    const float r = hg::norm(pts[i]);
    if (r < 0.45f) EXPECT_NEAR(w[i], 1.f, 1e-5);
    if (r > 0.55f) EXPECT_NEAR(w[i], 0.f, 1e-5);
  }
}

TEST(Sdf, WindingNumbersOfAnOpenBox) {
  auto box = hg::make_box({1, 1, 1});
  box.faces.erase(box.faces.end() - 2, box.faces.end());  // drop the +z face
  // From the centre the missing face subtends a sixth of the sphere.
  EXPECT_NEAR(hg::winding_number(box, {0, 0, 0}), 5.0 / 6, 1e-6);
  EXPECT_GT(hg::winding_number(box, {0, 0, -0.4f}), 0.9);
  EXPECT_GT(hg::winding_number(box, {0.3f, -0.3f, 0.2f}), 0.6);
  // Above the hole the winding number is the hole's solid angle / 4 pi, below 1/2: outside.
  EXPECT_NEAR(hg::winding_number(box, {0, 0, 1}), 1.0 / 6, 1e-6);
  EXPECT_LT(hg::winding_number(box, {0, 0, 0.6f}), 0.5);
  EXPECT_NEAR(hg::winding_number(box, {2, 0, 0}), 0.0, 0.02);
}

TEST(Sdf, UnsignedDistanceIsExact) {
  auto box = hg::make_box({1, 1, 1});
  EXPECT_NEAR(hg::unsigned_distance(box, {2, 0, 0}), 1.5f, 1e-6);
  EXPECT_NEAR(hg::unsigned_distance(box, {0, 0, 0.4f}), 0.1f, 1e-6);
  EXPECT_NEAR(hg::unsigned_distance(box, {1, 1, 1}), std::sqrt(0.75f), 1e-6);
  EXPECT_NEAR(hg::unsigned_distance(box, {1, 1, 0.2f}), std::sqrt(0.5f), 1e-6);
  // Against the analytic box SDF everywhere.
  for (const auto& p : random_points(300, -1.5f, 1.5f, 2))
    EXPECT_NEAR(hg::unsigned_distance(box, p), std::fabs(hg::sdf_box(p, {1, 1, 1})), 1e-5);
  EXPECT_THROW(hg::unsigned_distance(hg::TriMesh{}, {0, 0, 0}), hoi::Error);
}

TEST(Sdf, GridMatchesTheAnalyticSphere) {
  const float r = 0.5f;
  auto sphere = hg::make_uv_sphere(r, 32, 64);
  auto grid = hg::SdfGrid::from_mesh(sphere, 40, 0.1f);
  EXPECT_EQ(grid.nx, 40);
  EXPECT_EQ(grid.ny, 40);
  EXPECT_NEAR(grid.spacing, 1.2f / 39, 1e-6);
  EXPECT_NEAR(grid.origin.x, -0.6f, 1e-5);
  EXPECT_EQ(grid.tensor().sizes(), (std::vector<int64_t>{grid.nz, grid.ny, grid.nx}));
  // Every sample: sign and value.
  for (int k = 0; k < grid.nz; k += 3)
    for (int j = 0; j < grid.ny; ++j)
      for (int i = 0; i < grid.nx; ++i) {
        hg::Vec3f p = grid.origin + hg::Vec3f{float(i), float(j), float(k)} * grid.spacing;
        EXPECT_NEAR(grid.at(i, j, k), hg::sdf_sphere(p, r), 0.003f);
      }
  // Between samples, trilinear interpolation stays within a fraction of a voxel.
  auto pts = random_points(500, -0.6f, 0.6f, 5);
  auto P = to_tensor(pts);
  auto q = grid.query(P);  // [500]
  for (size_t i = 0; i < pts.size(); ++i) {
    EXPECT_NEAR(q[i].item<float>(), hg::sdf_sphere(pts[i], r), 0.25f * grid.spacing);
    EXPECT_NEAR(q[i].item<float>(), grid.query(pts[i]), 1e-5);
  }
  EXPECT_NEAR(grid.query(hg::Vec3f{0, 0, 0}), -r, grid.spacing);  // the cone tip, mid-voxel
}

TEST(Sdf, GridQueryGradientsPointOutwardAndFarPointsArePositive) {
  auto sphere = hg::make_uv_sphere(0.5f, 24, 48);
  auto grid = hg::SdfGrid::from_mesh(sphere, 32, 0.1f);
  torch::manual_seed(8);
  auto dirs = torch::randn({200, 3}, kF64);
  dirs = dirs / dirs.norm(2, -1, true);
  auto radii = 0.2 + 0.6 * torch::rand({200, 1}, kF64);
  // Inside, near the surface, outside within the grid, and far outside (radius up to 4).
  auto far = torch::cat({dirs * radii, dirs.index({Slice(0, 50)}) * 4}, 0).view({10, 25, 3});  // [10, 25, 3]
  auto P = far.clone().requires_grad_(true);
  auto d = grid.query(P);  // [10, 25]
  ASSERT_EQ(d.sizes(), (std::vector<int64_t>{10, 25}));
  EXPECT_EQ(d.scalar_type(), torch::kFloat64);
  d.sum().backward();
  auto g = P.grad().view({-1, 3});
  auto radial = far.view({-1, 3}) / far.view({-1, 3}).norm(2, -1, true);
  auto cosine = (g * radial).sum(-1) / g.norm(2, -1);
  // Within the grid the gradient is radial; far away the grid-box distance dominates it.
  EXPECT_GT(cosine.index({Slice(0, 200)}).min().item<double>(), 0.97);
  EXPECT_GT(cosine.index({Slice(200)}).min().item<double>(), 0.85);
  auto dv = d.view({-1});
  auto rad = far.view({-1, 3}).norm(2, -1);
  for (int64_t i = 0; i < rad.size(0); ++i) {
    if (rad[i].item<double>() < 0.45) EXPECT_LT(dv[i].item<double>(), 0);
    if (rad[i].item<double>() > 0.55) EXPECT_GT(dv[i].item<double>(), 0);
    // Far away: the value at the grid box plus the distance to it, never below the true distance.
    if (rad[i].item<double>() > 3) {
      EXPECT_GT(dv[i].item<double>(), rad[i].item<double>() - 0.5 - 0.01);
      EXPECT_LT(dv[i].item<double>(), rad[i].item<double>() - 0.5 + 0.35);
    }
  }
  EXPECT_NEAR(grid.query(hg::Vec3f{0, 0, 10}), 9.5f, 0.05f);
  // A cached grid tensor gives the same answer.
  auto cached = grid.tensor().to(torch::kFloat64);
  EXPECT_LT(max_abs(grid.query(far, cached), d.detach()), 1e-12);
}

TEST(Sdf, GridSignsOfATorusAndAnOpenBox) {
  auto torus = hg::make_torus(0.3f, 0.1f, 48, 16);
  auto g = hg::SdfGrid::from_mesh(torus, 32, 0.05f);
  EXPECT_GT(g.query(hg::Vec3f{0, 0, 0}), 0.15f);      // the hole
  EXPECT_LT(g.query(hg::Vec3f{0.3f, 0, 0}), -0.08f);  // the tube's core
  EXPECT_LT(g.query(hg::Vec3f{0, -0.3f, 0}), -0.08f);
  for (int k = 0; k < g.nz; ++k)
    for (int j = 0; j < g.ny; ++j)
      for (int i = 0; i < g.nx; ++i) {
        hg::Vec3f p = g.origin + hg::Vec3f{float(i), float(j), float(k)} * g.spacing;
        const float exact = hg::sdf_torus(p, 0.3f, 0.1f);
        if (std::fabs(exact) > 0.01f) EXPECT_EQ(g.at(i, j, k) < 0, exact < 0);
      }
  auto box = hg::make_box({1, 1, 1});
  box.faces.erase(box.faces.end() - 2, box.faces.end());
  auto gb = hg::SdfGrid::from_mesh(box, 16, 0.1f);
  EXPECT_NEAR(gb.query(hg::Vec3f{0, 0, 0}), -0.5f, 0.05f);  // a kink between samples
  EXPECT_NEAR(gb.query(hg::Vec3f{0, 0, -0.3f}), -0.2f, 0.02f);
  EXPECT_GT(gb.query(hg::Vec3f{0.8f, 0, 0}), 0.25f);
}

namespace {
TEST(Mesh, BoundaryEdgesFindHolesButNotSeams) {
  auto box = hoi::geometry::make_box({0.1f, 0.1f, 0.1f});
  ASSERT_TRUE(hoi::geometry::boundary_edges(box).empty());
  auto open = box;
  open.faces.erase(open.faces.begin(), open.faces.begin() + 2);  // one side of the box
  EXPECT_EQ(hoi::geometry::boundary_edges(open).size(), 4u);
  // A seam: one face's corner moved onto a copy of its vertex. Still closed.
  auto seam = box;
  seam.vertices.push_back(seam.vertices[seam.faces[0][0]]);
  seam.faces[0][0] = static_cast<int32_t>(seam.vertices.size() - 1);
  EXPECT_TRUE(hoi::geometry::boundary_edges(seam).empty());
}
}  // namespace

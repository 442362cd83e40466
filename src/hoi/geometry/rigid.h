// Small rigid maths on plain numbers, templated on the scalar: 3-vectors, 3x3 matrices,
// quaternions, poses and slerp. Float for mesh processing (sampling, winding numbers,
// rasterising), double for the data engine's per-frame poses: where per-point or per-frame
// LibTorch calls would cost more than the arithmetic.
#pragma once
#include <algorithm>
#include <cmath>

namespace hoi::geometry {

namespace detail {
template <typename T>
struct Same {
  using type = T;
};
}  // namespace detail
// A scalar argument that takes its type from the vector or matrix beside it (so `0.5 * v` works
// for a float vector) instead of taking part in template deduction.
template <typename T>
using ScalarOf = typename detail::Same<T>::type;

template <typename T>
struct Vec3 {
  T x = 0, y = 0, z = 0;
  Vec3() = default;
  Vec3(T x_, T y_, T z_) : x(x_), y(y_), z(z_) {}
  T& operator[](int i) { return i == 0 ? x : (i == 1 ? y : z); }
  T operator[](int i) const { return i == 0 ? x : (i == 1 ? y : z); }
  Vec3 operator+(const Vec3& o) const { return {x + o.x, y + o.y, z + o.z}; }
  Vec3 operator-(const Vec3& o) const { return {x - o.x, y - o.y, z - o.z}; }
  Vec3 operator-() const { return {-x, -y, -z}; }
  Vec3 operator*(T s) const { return {x * s, y * s, z * s}; }
  Vec3 operator/(T s) const { return {x / s, y / s, z / s}; }
  Vec3& operator+=(const Vec3& o) {
    x += o.x;
    y += o.y;
    z += o.z;
    return *this;
  }
  Vec3& operator-=(const Vec3& o) {
    x -= o.x;
    y -= o.y;
    z -= o.z;
    return *this;
  }
  Vec3& operator*=(T s) {
    x *= s;
    y *= s;
    z *= s;
    return *this;
  }
};

template <typename T>
Vec3<T> operator*(ScalarOf<T> s, const Vec3<T>& v) {
  return v * s;
}
template <typename T>
T dot(const Vec3<T>& a, const Vec3<T>& b) {
  return a.x * b.x + a.y * b.y + a.z * b.z;
}
template <typename T>
Vec3<T> cross(const Vec3<T>& a, const Vec3<T>& b) {
  return {a.y * b.z - a.z * b.y, a.z * b.x - a.x * b.z, a.x * b.y - a.y * b.x};
}
template <typename T>
T norm(const Vec3<T>& a) {
  return std::sqrt(dot(a, a));
}
// a / |a|; the zero vector stays zero.
template <typename T>
Vec3<T> normalized(const Vec3<T>& a) {
  T n = norm(a);
  return n > 0 ? a / n : Vec3<T>{0, 0, 0};
}
// The unit vector along a; +z for a (near) zero vector, so a direction is always defined.
template <typename T>
Vec3<T> direction(const Vec3<T>& a) {
  T n = norm(a);
  return n > T(1e-12) ? a * (T(1) / n) : Vec3<T>{0, 0, 1};
}
template <typename T>
Vec3<T> vmin(const Vec3<T>& a, const Vec3<T>& b) {
  return {std::fmin(a.x, b.x), std::fmin(a.y, b.y), std::fmin(a.z, b.z)};
}
template <typename T>
Vec3<T> vmax(const Vec3<T>& a, const Vec3<T>& b) {
  return {std::fmax(a.x, b.x), std::fmax(a.y, b.y), std::fmax(a.z, b.z)};
}
template <typename U, typename T>
Vec3<U> vec_cast(const Vec3<T>& v) {
  return {static_cast<U>(v.x), static_cast<U>(v.y), static_cast<U>(v.z)};
}

// Row-major 3x3 rotation (or any linear map) acting on Vec3.
template <typename T>
struct Mat3 {
  T m[3][3] = {{1, 0, 0}, {0, 1, 0}, {0, 0, 1}};
  Vec3<T> operator*(const Vec3<T>& v) const {
    return {m[0][0] * v.x + m[0][1] * v.y + m[0][2] * v.z, m[1][0] * v.x + m[1][1] * v.y + m[1][2] * v.z,
            m[2][0] * v.x + m[2][1] * v.y + m[2][2] * v.z};
  }
  Mat3 operator*(const Mat3& o) const {
    Mat3 r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r.m[i][j] = m[i][0] * o.m[0][j] + m[i][1] * o.m[1][j] + m[i][2] * o.m[2][j];
    return r;
  }
  Mat3 transposed() const {
    Mat3 r;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) r.m[i][j] = m[j][i];
    return r;
  }
};

template <typename U, typename T>
Mat3<U> mat_cast(const Mat3<T>& a) {
  Mat3<U> r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r.m[i][j] = static_cast<U>(a.m[i][j]);
  return r;
}

template <typename T>
Mat3<T> from_columns(const Vec3<T>& a, const Vec3<T>& b, const Vec3<T>& c) {
  Mat3<T> r;
  const Vec3<T> cols[3] = {a, b, c};
  for (int j = 0; j < 3; ++j) {
    r.m[0][j] = cols[j].x;
    r.m[1][j] = cols[j].y;
    r.m[2][j] = cols[j].z;
  }
  return r;
}

// Rotation by `angle` radians about the unit axis `k` (Rodrigues).
template <typename T>
Mat3<T> rotation_about_unit(const Vec3<T>& k, ScalarOf<T> angle) {
  const T c = std::cos(angle), s = std::sin(angle), t = 1 - c;
  Mat3<T> r;
  // clang-format off
  r.m[0][0] = c + k.x * k.x * t;       r.m[0][1] = k.x * k.y * t - k.z * s; r.m[0][2] = k.x * k.z * t + k.y * s;
  r.m[1][0] = k.y * k.x * t + k.z * s; r.m[1][1] = c + k.y * k.y * t;       r.m[1][2] = k.y * k.z * t - k.x * s;
  r.m[2][0] = k.z * k.x * t - k.y * s; r.m[2][1] = k.z * k.y * t + k.x * s; r.m[2][2] = c + k.z * k.z * t;
  // clang-format on
  return r;
}
// Rotation by `angle` radians about `axis` (normalised first).
template <typename T>
Mat3<T> rotation_about(const Vec3<T>& axis, ScalarOf<T> angle) {
  return rotation_about_unit(normalized(axis), angle);
}
template <typename T>
Mat3<T> rotation_z(T angle) {
  return rotation_about_unit(Vec3<T>{0, 0, 1}, angle);
}

// Rotation angle between two rotations (radians).
template <typename T>
T angle_between(const Mat3<T>& A, const Mat3<T>& B) {
  const Mat3<T> D = A.transposed() * B;
  const T c = std::clamp((D.m[0][0] + D.m[1][1] + D.m[2][2] - 1) / 2, T(-1), T(1));
  return std::acos(c);
}

template <typename T>
struct Quat {
  T w = 1, x = 0, y = 0, z = 0;
};

// The unit quaternion of a rotation matrix (Shepperd's branches on the largest diagonal term).
template <typename T>
Quat<T> quat_from_matrix(const Mat3<T>& R) {
  const auto& m = R.m;
  Quat<T> q;
  const T tr = m[0][0] + m[1][1] + m[2][2];
  if (tr > 0) {
    const T s = std::sqrt(tr + T(1)) * 2;
    q = {T(0.25) * s, (m[2][1] - m[1][2]) / s, (m[0][2] - m[2][0]) / s, (m[1][0] - m[0][1]) / s};
  } else if (m[0][0] > m[1][1] && m[0][0] > m[2][2]) {
    const T s = std::sqrt(T(1) + m[0][0] - m[1][1] - m[2][2]) * 2;
    q = {(m[2][1] - m[1][2]) / s, T(0.25) * s, (m[0][1] + m[1][0]) / s, (m[0][2] + m[2][0]) / s};
  } else if (m[1][1] > m[2][2]) {
    const T s = std::sqrt(T(1) + m[1][1] - m[0][0] - m[2][2]) * 2;
    q = {(m[0][2] - m[2][0]) / s, (m[0][1] + m[1][0]) / s, T(0.25) * s, (m[1][2] + m[2][1]) / s};
  } else {
    const T s = std::sqrt(T(1) + m[2][2] - m[0][0] - m[1][1]) * 2;
    q = {(m[1][0] - m[0][1]) / s, (m[0][2] + m[2][0]) / s, (m[1][2] + m[2][1]) / s, T(0.25) * s};
  }
  const T n = std::sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
  return {q.w / n, q.x / n, q.y / n, q.z / n};
}

template <typename T>
Mat3<T> matrix_from_quat(const Quat<T>& q) {
  Mat3<T> r;
  const T w = q.w, x = q.x, y = q.y, z = q.z;
  // clang-format off
  r.m[0][0] = 1 - 2 * (y * y + z * z); r.m[0][1] = 2 * (x * y - w * z);     r.m[0][2] = 2 * (x * z + w * y);
  r.m[1][0] = 2 * (x * y + w * z);     r.m[1][1] = 1 - 2 * (x * x + z * z); r.m[1][2] = 2 * (y * z - w * x);
  r.m[2][0] = 2 * (x * z - w * y);     r.m[2][1] = 2 * (y * z + w * x);     r.m[2][2] = 1 - 2 * (x * x + y * y);
  // clang-format on
  return r;
}

// Spherical interpolation from rotation A (s = 0) to B (s = 1) along the shorter arc; linear
// (then renormalised) where the two are within ~1.8° of each other.
template <typename T>
Mat3<T> slerp(const Mat3<T>& A, const Mat3<T>& B, ScalarOf<T> s) {
  Quat<T> a = quat_from_matrix(A), b = quat_from_matrix(B);
  T d = a.w * b.w + a.x * b.x + a.y * b.y + a.z * b.z;
  if (d < 0) {
    b = {-b.w, -b.x, -b.y, -b.z};
    d = -d;
  }
  T wa, wb;
  if (d > T(0.9995)) {
    wa = 1 - s;
    wb = s;
  } else {
    const T th = std::acos(std::min(T(1), d));
    wa = std::sin((1 - s) * th) / std::sin(th);
    wb = std::sin(s * th) / std::sin(th);
  }
  const Quat<T> q{wa * a.w + wb * b.w, wa * a.x + wb * b.x, wa * a.y + wb * b.y, wa * a.z + wb * b.z};
  const T n = std::sqrt(q.w * q.w + q.x * q.x + q.y * q.y + q.z * q.z);
  return matrix_from_quat(Quat<T>{q.w / n, q.x / n, q.y / n, q.z / n});
}

// A rigid pose: x_world = R · x_local + t.
template <typename T>
struct Pose {
  Mat3<T> R;
  Vec3<T> t;
};

using Vec3f = Vec3<float>;
using Mat3f = Mat3<float>;
using Vec3d = Vec3<double>;
using Mat3d = Mat3<double>;
using Posed = Pose<double>;

}  // namespace hoi::geometry

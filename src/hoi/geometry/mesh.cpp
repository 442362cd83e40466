// Triangle-mesh utilities for the object library and renderers: normals, areas, reproducible
// area-weighted sampling, farthest-point sampling and closed, outward-wound procedural primitives.
#include "hoi/geometry/mesh.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <map>
#include <random>
#include <string>
#include <utility>
#include <vector>

#include "hoi/core/error.h"

namespace hoi::geometry {
namespace {

constexpr double kPi = 3.14159265358979323846;

// Uniform in [0, 1) from the top 53 bits: the same numbers on every platform and standard library.
double uniform01(std::mt19937_64& rng) { return static_cast<double>(rng() >> 11) * 0x1.0p-53; }

Vec3f face_cross(const TriMesh& m, const std::array<int32_t, 3>& f) {
  const Vec3f& a = m.vertices[f[0]];
  return cross(m.vertices[f[1]] - a, m.vertices[f[2]] - a);
}

void add_quad(TriMesh& m, int32_t a, int32_t b, int32_t c, int32_t d) {
  m.faces.push_back({a, b, c});
  m.faces.push_back({a, c, d});
}

float det(const Mat3f& R) {
  const auto& m = R.m;
  return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
         m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
}

// A mirroring map turns outward counter-clockwise faces clockwise: swap two corners back.
void flip_faces(TriMesh& m) {
  for (auto& f : m.faces) std::swap(f[1], f[2]);
}

void check_positive(float v, const char* fn, const char* arg) {
  check(std::isfinite(v) && v > 0, std::string("hoi::geometry::") + fn + ": " + arg + " = " + std::to_string(v) +
                                       " must be a positive finite length");
}

void check_count(int v, int min, const char* fn, const char* arg) {
  check(v >= min, std::string("hoi::geometry::") + fn + ": " + arg + " = " + std::to_string(v) +
                      " is too small; pass at least " + std::to_string(min));
}

// Closed surface of revolution about z from a profile of (radius, z) rings between two poles:
// the poles are single vertices and each ring's seam vertex is shared, so the mesh is watertight.
// `rx`, `ry` scale the unit circle of each ring (ellipses for the ellipsoid).
TriMesh revolve_between_poles(float z_north, float z_south, const std::vector<std::pair<float, float>>& rings, float rx,
                              float ry, int segments) {
  TriMesh m;
  m.vertices.push_back({0, 0, z_north});
  for (const auto& [r, z] : rings)
    for (int j = 0; j < segments; ++j) {
      double phi = 2 * kPi * j / segments;
      m.vertices.push_back({static_cast<float>(rx * r * std::cos(phi)), static_cast<float>(ry * r * std::sin(phi)), z});
    }
  const auto south = static_cast<int32_t>(m.vertices.size());
  m.vertices.push_back({0, 0, z_south});
  auto ring = [&](size_t i, int j) {
    return static_cast<int32_t>(1 + i * segments + static_cast<size_t>(j % segments));
  };
  for (int j = 0; j < segments; ++j) m.faces.push_back({0, ring(0, j), ring(0, j + 1)});
  for (size_t i = 0; i + 1 < rings.size(); ++i)
    for (int j = 0; j < segments; ++j) add_quad(m, ring(i, j), ring(i + 1, j), ring(i + 1, j + 1), ring(i, j + 1));
  const size_t last = rings.size() - 1;
  for (int j = 0; j < segments; ++j) m.faces.push_back({ring(last, j), south, ring(last, j + 1)});
  return m;
}

}  // namespace

Aabb bounds(const std::vector<Vec3f>& points) {
  check(!points.empty(), "hoi::geometry::bounds: the point list is empty; pass at least one point");
  Aabb box{points[0], points[0]};
  for (const auto& p : points) {
    box.lo = vmin(box.lo, p);
    box.hi = vmax(box.hi, p);
  }
  return box;
}

std::vector<Vec3f> face_normals(const TriMesh& mesh) {
  std::vector<Vec3f> n(mesh.faces.size());
  for (size_t f = 0; f < mesh.faces.size(); ++f) n[f] = normalized(face_cross(mesh, mesh.faces[f]));
  return n;
}

std::vector<Vec3f> vertex_normals(const TriMesh& mesh) {
  std::vector<Vec3f> n(mesh.vertices.size());
  for (const auto& f : mesh.faces) {
    Vec3f c = face_cross(mesh, f);  // length = 2 * area: area weighting for free
    for (int k = 0; k < 3; ++k) n[f[k]] += c;
  }
  for (auto& v : n) v = normalized(v);
  return n;
}

double surface_area(const TriMesh& mesh) {
  double area = 0;
  for (const auto& f : mesh.faces) area += 0.5 * norm(face_cross(mesh, f));
  return area;
}

void validate(const TriMesh& mesh, const std::string& what) {
  // Messages are built only on failure: this runs on every distance query.
  const auto nv = static_cast<int64_t>(mesh.vertices.size());
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    const Vec3f& v = mesh.vertices[i];
    if (!(std::isfinite(v.x) && std::isfinite(v.y) && std::isfinite(v.z)))
      throw Error(what + ": vertex " + std::to_string(i) + " is not finite (NaN or inf); fix or drop it");
  }
  for (size_t f = 0; f < mesh.faces.size(); ++f)
    for (int k = 0; k < 3; ++k)
      if (mesh.faces[f][k] < 0 || mesh.faces[f][k] >= nv)
        throw Error(what + ": face " + std::to_string(f) + " uses vertex " + std::to_string(mesh.faces[f][k]) +
                    " but the mesh has " + std::to_string(nv) + " vertices; faces index from 0");
}

TriMesh transformed(const TriMesh& mesh, const Mat3f& R, const Vec3f& t) {
  TriMesh out = mesh;
  for (auto& v : out.vertices) v = R * v + t;
  if (det(R) < 0) flip_faces(out);
  return out;
}

TriMesh scaled(const TriMesh& mesh, const Vec3f& s) {
  TriMesh out = mesh;
  for (auto& v : out.vertices) v = {v.x * s.x, v.y * s.y, v.z * s.z};
  if (s.x * s.y * s.z < 0) flip_faces(out);
  return out;
}

TriMesh merged(const std::vector<TriMesh>& meshes) {
  TriMesh out;
  for (const auto& m : meshes) {
    const auto offset = static_cast<int32_t>(out.vertices.size());
    out.vertices.insert(out.vertices.end(), m.vertices.begin(), m.vertices.end());
    for (const auto& f : m.faces) out.faces.push_back({f[0] + offset, f[1] + offset, f[2] + offset});
  }
  return out;
}

SurfaceSamples sample_surface(const TriMesh& mesh, int n, uint64_t seed) {
  check(n >= 0, "hoi::geometry::sample_surface: n = " + std::to_string(n) + " is negative");
  std::vector<double> cumulative(mesh.faces.size());
  double total = 0;
  for (size_t f = 0; f < mesh.faces.size(); ++f) {
    total += 0.5 * norm(face_cross(mesh, mesh.faces[f]));
    cumulative[f] = total;
  }
  check(total > 0, "hoi::geometry::sample_surface: the mesh has no area (" + std::to_string(mesh.faces.size()) +
                       " faces); pass a mesh with triangles");
  const std::vector<Vec3f> normals = face_normals(mesh);
  std::mt19937_64 rng(seed);
  SurfaceSamples s;
  s.points.reserve(n);
  s.normals.reserve(n);
  s.face.reserve(n);
  for (int i = 0; i < n; ++i) {
    const double u = uniform01(rng) * total;
    auto f = static_cast<size_t>(std::upper_bound(cumulative.begin(), cumulative.end(), u) - cumulative.begin());
    f = std::min(f, cumulative.size() - 1);
    // sqrt(r1) makes the barycentric coordinates uniform over the triangle.
    const double s1 = std::sqrt(uniform01(rng)), r2 = uniform01(rng);
    const auto& tri = mesh.faces[f];
    const Vec3f& a = mesh.vertices[tri[0]];
    const Vec3f& b = mesh.vertices[tri[1]];
    const Vec3f& c = mesh.vertices[tri[2]];
    s.points.push_back(a * static_cast<float>(1 - s1) + b * static_cast<float>(s1 * (1 - r2)) +
                       c * static_cast<float>(s1 * r2));
    s.normals.push_back(normals[f]);
    s.face.push_back(static_cast<int32_t>(f));
  }
  return s;
}

std::vector<int32_t> farthest_point_sampling(const std::vector<Vec3f>& points, int k, int start) {
  const auto n = static_cast<int>(points.size());
  check(k >= 0 && k <= n, "hoi::geometry::farthest_point_sampling: k = " + std::to_string(k) + " but there are " +
                              std::to_string(n) + " points; pass 0 <= k <= n");
  if (k == 0) return {};
  check(start >= 0 && start < n, "hoi::geometry::farthest_point_sampling: start = " + std::to_string(start) +
                                     " is outside the " + std::to_string(n) + " points");
  std::vector<int32_t> picked{start};
  picked.reserve(k);
  std::vector<float> nearest(points.size(), std::numeric_limits<float>::infinity());
  int current = start;
  while (static_cast<int>(picked.size()) < k) {
    int best = 0;
    float best_d = -1;
    for (int i = 0; i < n; ++i) {
      Vec3f d = points[i] - points[current];
      nearest[i] = std::min(nearest[i], dot(d, d));
      if (nearest[i] > best_d) {
        best_d = nearest[i];
        best = i;
      }
    }
    picked.push_back(best);
    current = best;
  }
  return picked;
}

TriMesh make_box(const Vec3f& size) {
  check_positive(size.x, "make_box", "size.x");
  check_positive(size.y, "make_box", "size.y");
  check_positive(size.z, "make_box", "size.z");
  TriMesh m;
  const Vec3f h = size * 0.5f;
  for (int i = 0; i < 8; ++i)  // corner i: bit 0 = +x, bit 1 = +y, bit 2 = +z
    m.vertices.push_back({(i & 1) ? h.x : -h.x, (i & 2) ? h.y : -h.y, (i & 4) ? h.z : -h.z});
  add_quad(m, 0, 4, 6, 2);  // -x
  add_quad(m, 1, 3, 7, 5);  // +x
  add_quad(m, 0, 1, 5, 4);  // -y
  add_quad(m, 2, 6, 7, 3);  // +y
  add_quad(m, 0, 2, 3, 1);  // -z
  add_quad(m, 4, 5, 7, 6);  // +z
  return m;
}

TriMesh make_uv_sphere(float radius, int rings, int segments) {
  check_positive(radius, "make_uv_sphere", "radius");
  return make_ellipsoid({radius, radius, radius}, rings, segments);
}

TriMesh make_ellipsoid(const Vec3f& radii, int rings, int segments) {
  check_positive(radii.x, "make_ellipsoid", "radii.x");
  check_positive(radii.y, "make_ellipsoid", "radii.y");
  check_positive(radii.z, "make_ellipsoid", "radii.z");
  check_count(rings, 2, "make_ellipsoid", "rings");
  check_count(segments, 3, "make_ellipsoid", "segments");
  std::vector<std::pair<float, float>> profile;  // (unit ring radius, z), north to south
  for (int i = 1; i < rings; ++i) {
    double theta = kPi * i / rings;
    profile.emplace_back(static_cast<float>(std::sin(theta)), static_cast<float>(radii.z * std::cos(theta)));
  }
  return revolve_between_poles(radii.z, -radii.z, profile, radii.x, radii.y, segments);
}

TriMesh make_cylinder(float radius, float height, int segments) {
  check_positive(radius, "make_cylinder", "radius");
  check_positive(height, "make_cylinder", "height");
  check_count(segments, 3, "make_cylinder", "segments");
  // The cap centres act as the poles; the rims are shared by caps and side.
  const float h = height * 0.5f;
  return revolve_between_poles(h, -h, {{radius, h}, {radius, -h}}, 1, 1, segments);
}

TriMesh make_capsule(float radius, float length, int rings, int segments) {
  check_positive(radius, "make_capsule", "radius");
  check(std::isfinite(length) && length >= 2 * radius,
        "hoi::geometry::make_capsule: length = " + std::to_string(length) +
            " is the total length including both caps, so it must be >= 2 * radius = " + std::to_string(2 * radius));
  check_count(rings, 1, "make_capsule", "rings (latitude bands per cap)");
  check_count(segments, 3, "make_capsule", "segments");
  // `rings` latitude bands per hemispherical cap; the equator rings bound the cylindrical part
  // and merge into one when it has zero length (a sphere).
  const float half_cyl = length * 0.5f - radius;
  std::vector<std::pair<float, float>> profile;
  for (int i = 1; i <= rings; ++i) {
    double theta = 0.5 * kPi * i / rings;
    profile.emplace_back(static_cast<float>(radius * std::sin(theta)),
                         static_cast<float>(half_cyl + radius * std::cos(theta)));
  }
  const std::vector<std::pair<float, float>> upper = profile;
  for (size_t i = upper.size(); i-- > 0;) {
    if (i + 1 == upper.size() && half_cyl == 0) continue;
    profile.emplace_back(upper[i].first, -upper[i].second);
  }
  return revolve_between_poles(half_cyl + radius, -half_cyl - radius, profile, 1, 1, segments);
}

TriMesh make_torus(float major_radius, float minor_radius, int major_segments, int minor_segments) {
  check_positive(major_radius, "make_torus", "major_radius");
  check_positive(minor_radius, "make_torus", "minor_radius");
  check(minor_radius < major_radius, "hoi::geometry::make_torus: minor_radius = " + std::to_string(minor_radius) +
                                         " must be below major_radius = " + std::to_string(major_radius) +
                                         " (a ring torus)");
  check_count(major_segments, 3, "make_torus", "major_segments");
  check_count(minor_segments, 3, "make_torus", "minor_segments");
  TriMesh m;
  for (int i = 0; i < major_segments; ++i) {
    double u = 2 * kPi * i / major_segments;
    for (int j = 0; j < minor_segments; ++j) {
      double v = 2 * kPi * j / minor_segments;
      double r = major_radius + minor_radius * std::cos(v);
      m.vertices.push_back({static_cast<float>(r * std::cos(u)), static_cast<float>(r * std::sin(u)),
                            static_cast<float>(minor_radius * std::sin(v))});
    }
  }
  auto id = [&](int i, int j) {
    return static_cast<int32_t>((i % major_segments) * minor_segments + (j % minor_segments));
  };
  for (int i = 0; i < major_segments; ++i)
    for (int j = 0; j < minor_segments; ++j) add_quad(m, id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1));
  return m;
}

namespace {

// For each vertex the first vertex at the same position (within 1 micrometre): meshes exported
// for rendering split vertices along texture seams, which are not holes.
std::vector<int32_t> welded(const TriMesh& mesh) {
  std::map<std::array<int64_t, 3>, int32_t> first;
  std::vector<int32_t> rep(mesh.vertices.size());
  for (size_t i = 0; i < mesh.vertices.size(); ++i) {
    const auto& v = mesh.vertices[i];
    const std::array<int64_t, 3> key = {std::llround(v.x * 1e6), std::llround(v.y * 1e6), std::llround(v.z * 1e6)};
    rep[i] = first.emplace(key, static_cast<int32_t>(i)).first->second;
  }
  return rep;
}

}  // namespace

std::vector<std::array<int32_t, 2>> boundary_edges(const TriMesh& mesh) {
  const auto rep = welded(mesh);
  std::map<std::pair<int32_t, int32_t>, int> uses;  // undirected welded edge -> faces using it
  for (const auto& f : mesh.faces)
    for (int k = 0; k < 3; ++k) {
      const int32_t a = rep[f[k]], b = rep[f[(k + 1) % 3]];
      ++uses[{std::min(a, b), std::max(a, b)}];
    }
  std::vector<std::array<int32_t, 2>> out;
  for (const auto& f : mesh.faces)
    for (int k = 0; k < 3; ++k) {
      const int32_t a = rep[f[k]], b = rep[f[(k + 1) % 3]];
      if (uses[{std::min(a, b), std::max(a, b)}] == 1) out.push_back({a, b});
    }
  return out;
}

}  // namespace hoi::geometry

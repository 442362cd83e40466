// Signed distances for the penetration and contact losses: analytic ones for primitives, exact
// winding numbers and distances for meshes, and a BVH-accelerated grid with differentiable lookup.
#include "hoi/geometry/sdf.h"

#include <ATen/Parallel.h>
#include <torch/nn/functional/vision.h>

#include <algorithm>
#include <array>
#include <cmath>
#include <limits>
#include <string>
#include <vector>

#include "hoi/core/error.h"

namespace hoi::geometry {
namespace {

constexpr double kFourPi = 4 * 3.14159265358979323846;

Vec3d to_d(const Vec3f& v) { return vec_cast<double>(v); }

// Signed solid angle of triangle (a, b, c), given relative to the viewpoint (Van Oosterom and
// Strackee 1983); positive when the triangle is counter-clockwise seen from the viewpoint's side.
// A viewpoint in the triangle's plane gets 0, the mean of the two sides' +-2pi limits, so points
// on a closed surface have winding number 1/2.
double solid_angle(const Vec3d& a, const Vec3d& b, const Vec3d& c) {
  const double num = dot(a, cross(b, c));
  if (num == 0) return 0;
  const double la = norm(a), lb = norm(b), lc = norm(c);
  const double den = la * lb * lc + dot(a, b) * lc + dot(b, c) * la + dot(c, a) * lb;
  return 2 * std::atan2(num, den);
}

double triangle_winding(const TriMesh& m, const std::array<int32_t, 3>& f, const Vec3d& p) {
  return solid_angle(to_d(m.vertices[f[0]]) - p, to_d(m.vertices[f[1]]) - p, to_d(m.vertices[f[2]]) - p);
}

// Squared distance from p to triangle (a, b, c): Ericson, Real-Time Collision Detection, 5.1.5.
float point_triangle_dist2(const Vec3f& p, const Vec3f& a, const Vec3f& b, const Vec3f& c) {
  const Vec3f ab = b - a, ac = c - a, ap = p - a;
  const float d1 = geometry::dot(ab, ap), d2 = geometry::dot(ac, ap);
  auto dist2 = [&](const Vec3f& q) { return geometry::dot(p - q, p - q); };
  if (d1 <= 0 && d2 <= 0) return dist2(a);
  const Vec3f bp = p - b;
  const float d3 = geometry::dot(ab, bp), d4 = geometry::dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return dist2(b);
  const float vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return dist2(a + ab * (d1 / (d1 - d3)));
  const Vec3f cp = p - c;
  const float d5 = geometry::dot(ab, cp), d6 = geometry::dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return dist2(c);
  const float vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return dist2(a + ac * (d2 / (d2 - d6)));
  const float va = d3 * d6 - d5 * d4;
  if (va <= 0 && (d4 - d3) >= 0 && (d5 - d6) >= 0) return dist2(b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6))));
  const float denom = 1 / (va + vb + vc);
  if (!std::isfinite(denom)) {  // degenerate (zero-area) triangle: nearest of its edges
    auto seg = [&](const Vec3f& s0, const Vec3f& s1) {
      const Vec3f d = s1 - s0;
      const float len2 = geometry::dot(d, d);
      const float t = len2 > 0 ? std::clamp(geometry::dot(p - s0, d) / len2, 0.f, 1.f) : 0.f;
      return dist2(s0 + d * t);
    };
    return std::min({seg(a, b), seg(b, c), seg(c, a)});
  }
  return dist2(a + ab * (vb * denom) + ac * (vc * denom));
}

float box_dist2(const Vec3f& p, const Vec3f& lo, const Vec3f& hi) {
  const Vec3f d = vmax(vmax(lo - p, p - hi), Vec3f{0, 0, 0});
  return geometry::dot(d, d);
}

void check_mesh(const TriMesh& mesh, const std::string& fn) {
  validate(mesh, "hoi::geometry::" + fn + ": mesh");
  check(!mesh.faces.empty(), "hoi::geometry::" + fn + ": the mesh has no faces; pass a triangle mesh");
}

void check_positive(float v, const char* fn, const char* arg) {
  check(std::isfinite(v) && v > 0, std::string("hoi::geometry::") + fn + ": " + arg + " = " + std::to_string(v) +
                                       " must be a positive finite length");
}

void check_capsule(float radius, float length, const char* fn) {
  check_positive(radius, fn, "radius");
  check(std::isfinite(length) && length >= 2 * radius,
        std::string("hoi::geometry::") + fn + ": length = " + std::to_string(length) +
            " is the total length including both caps, so it must be >= 2 * radius");
}

void check_points(const torch::Tensor& p, const char* fn) {
  check(p.defined() && p.dim() >= 1 && p.size(-1) == 3,
        std::string("hoi::geometry::") + fn + ": points must have shape [...,3]; reshape them");
}

// |v| over the last dimension with a zero (not NaN) gradient at v = 0.
torch::Tensor safe_norm(const torch::Tensor& v) {
  auto n2 = (v * v).sum(-1);
  auto pos = n2 > 0;
  return torch::where(pos, torch::sqrt(torch::where(pos, n2, torch::ones_like(n2))), torch::zeros_like(n2));
}

torch::Tensor xy(const torch::Tensor& p) { return p.index({torch::indexing::Ellipsis, torch::indexing::Slice(0, 2)}); }

// Bounding-volume hierarchy over the triangles, for nearest-triangle queries and Barill et al.'s
// (2018) fast winding numbers: a node far from the query point (distance > kBeta * radius)
// contributes through its dipole term, the rest exactly.
class TriangleBvh {
 public:
  explicit TriangleBvh(const TriMesh& mesh) : mesh_(mesh) {
    const size_t n = mesh.faces.size();
    order_.resize(n);
    centroid_.resize(n);
    for (size_t f = 0; f < n; ++f) {
      order_[f] = static_cast<int32_t>(f);
      const auto& t = mesh.faces[f];
      centroid_[f] = (mesh.vertices[t[0]] + mesh.vertices[t[1]] + mesh.vertices[t[2]]) / 3.f;
    }
    nodes_.reserve(2 * n / kLeafSize + 2);
    build(0, static_cast<int32_t>(n));
  }

  // Squared distance to the nearest triangle, searching only below `bound2` (an upper bound,
  // e.g. from a neighbouring query); returns infinity when nothing is closer than the bound.
  float nearest_dist2(const Vec3f& p, float bound2) const {
    float best = bound2;
    int32_t stack[64];
    int top = 0;
    stack[top++] = 0;
    while (top > 0) {
      const Node& node = nodes_[stack[--top]];
      if (box_dist2(p, node.lo, node.hi) >= best) continue;
      if (node.left < 0) {
        for (int32_t i = node.begin; i < node.end; ++i) {
          const auto& t = mesh_.faces[order_[i]];
          best =
              std::min(best, point_triangle_dist2(p, mesh_.vertices[t[0]], mesh_.vertices[t[1]], mesh_.vertices[t[2]]));
        }
        continue;
      }
      const float dl = box_dist2(p, nodes_[node.left].lo, nodes_[node.left].hi);
      const float dr = box_dist2(p, nodes_[node.right].lo, nodes_[node.right].hi);
      // Push the farther child first so the nearer one is searched first.
      if (dl < dr) {
        stack[top++] = node.right;
        stack[top++] = node.left;
      } else {
        stack[top++] = node.left;
        stack[top++] = node.right;
      }
    }
    return best < bound2 ? best : std::numeric_limits<float>::infinity();
  }

  double winding_number(const Vec3f& pf) const {
    const Vec3d p = to_d(pf);
    double omega = 0;
    int32_t stack[64];
    int top = 0;
    stack[top++] = 0;
    while (top > 0) {
      const Node& node = nodes_[stack[--top]];
      const Vec3d r = node.centre - p;
      const double d = norm(r);
      if (d > kBeta * node.radius) {
        omega += dot(r, node.area_normal) / (d * d * d);
      } else if (node.left < 0) {
        for (int32_t i = node.begin; i < node.end; ++i) omega += triangle_winding(mesh_, mesh_.faces[order_[i]], p);
      } else {
        stack[top++] = node.left;
        stack[top++] = node.right;
      }
    }
    return omega / kFourPi;
  }

 private:
  static constexpr int32_t kLeafSize = 8;
  static constexpr double kBeta = 2.0;

  struct Node {
    Vec3f lo, hi;                   // bounds of the node's triangles
    int32_t left = -1, right = -1;  // children; -1 for a leaf
    int32_t begin = 0, end = 0;     // the leaf's range in order_
    Vec3d centre;                   // area-weighted centroid
    Vec3d area_normal;              // sum of area * unit normal
    double radius = 0;              // bounds every triangle point's distance from centre
  };

  int32_t build(int32_t begin, int32_t end) {
    const auto id = static_cast<int32_t>(nodes_.size());
    nodes_.emplace_back();
    Node node;
    node.begin = begin;
    node.end = end;
    node.lo = node.hi = mesh_.vertices[mesh_.faces[order_[begin]][0]];
    Vec3f clo = centroid_[order_[begin]], chi = clo;
    double area = 0;
    Vec3d weighted{0, 0, 0};
    for (int32_t i = begin; i < end; ++i) {
      const auto& t = mesh_.faces[order_[i]];
      for (int k = 0; k < 3; ++k) {
        node.lo = vmin(node.lo, mesh_.vertices[t[k]]);
        node.hi = vmax(node.hi, mesh_.vertices[t[k]]);
      }
      clo = vmin(clo, centroid_[order_[i]]);
      chi = vmax(chi, centroid_[order_[i]]);
      const Vec3d a = to_d(mesh_.vertices[t[0]]);
      const Vec3d n = cross(to_d(mesh_.vertices[t[1]]) - a, to_d(mesh_.vertices[t[2]]) - a);
      const double w = 0.5 * norm(n);
      const Vec3d c = to_d(centroid_[order_[i]]);
      node.area_normal = {node.area_normal.x + 0.5 * n.x, node.area_normal.y + 0.5 * n.y,
                          node.area_normal.z + 0.5 * n.z};
      weighted = {weighted.x + w * c.x, weighted.y + w * c.y, weighted.z + w * c.z};
      area += w;
    }
    node.centre =
        area > 0 ? Vec3d{weighted.x / area, weighted.y / area, weighted.z / area} : to_d((node.lo + node.hi) * 0.5f);
    for (int corner = 0; corner < 8; ++corner) {
      const Vec3f q{(corner & 1) ? node.hi.x : node.lo.x, (corner & 2) ? node.hi.y : node.lo.y,
                    (corner & 4) ? node.hi.z : node.lo.z};
      node.radius = std::max(node.radius, norm(to_d(q) - node.centre));
    }
    if (end - begin > kLeafSize) {
      const Vec3f ext = chi - clo;
      const int axis = ext.x >= ext.y && ext.x >= ext.z ? 0 : (ext.y >= ext.z ? 1 : 2);
      const int32_t mid = begin + (end - begin) / 2;
      std::nth_element(order_.begin() + begin, order_.begin() + mid, order_.begin() + end,
                       [&](int32_t a, int32_t b) { return centroid_[a][axis] < centroid_[b][axis]; });
      node.left = build(begin, mid);
      node.right = build(mid, end);
    }
    nodes_[id] = node;
    return id;
  }

  const TriMesh& mesh_;
  std::vector<int32_t> order_;
  std::vector<Vec3f> centroid_;
  std::vector<Node> nodes_;
};

}  // namespace

// ---- analytic SDFs ----------------------------------------------------------------------------

torch::Tensor sdf_box(const torch::Tensor& p, const Vec3f& size) {
  check_points(p, "sdf_box");
  check_positive(size.x, "sdf_box", "size.x");
  check_positive(size.y, "sdf_box", "size.y");
  check_positive(size.z, "sdf_box", "size.z");
  auto half = torch::tensor({size.x * 0.5f, size.y * 0.5f, size.z * 0.5f}).to(p.options());
  auto q = p.abs() - half;  // [...,3]
  return safe_norm(q.clamp_min(0)) + q.amax(-1).clamp_max(0);
}

torch::Tensor sdf_sphere(const torch::Tensor& p, float radius) {
  check_points(p, "sdf_sphere");
  check_positive(radius, "sdf_sphere", "radius");
  return safe_norm(p) - radius;
}

torch::Tensor sdf_cylinder(const torch::Tensor& p, float radius, float height) {
  check_points(p, "sdf_cylinder");
  check_positive(radius, "sdf_cylinder", "radius");
  check_positive(height, "sdf_cylinder", "height");
  auto d = torch::stack({safe_norm(xy(p)) - radius, p.select(-1, 2).abs() - height * 0.5f},
                        -1);  // [...,2]
  return d.amax(-1).clamp_max(0) + safe_norm(d.clamp_min(0));
}

torch::Tensor sdf_capsule(const torch::Tensor& p, float radius, float length) {
  check_points(p, "sdf_capsule");
  check_capsule(radius, length, "sdf_capsule");
  const double half_cyl = length * 0.5 - radius;
  auto z = p.select(-1, 2);
  auto q = torch::cat({xy(p), (z - z.clamp(-half_cyl, half_cyl)).unsqueeze(-1)}, -1);  // [...,3]
  return safe_norm(q) - radius;
}

torch::Tensor sdf_torus(const torch::Tensor& p, float major_radius, float minor_radius) {
  check_points(p, "sdf_torus");
  check_positive(major_radius, "sdf_torus", "major_radius");
  check_positive(minor_radius, "sdf_torus", "minor_radius");
  auto q = torch::stack({safe_norm(xy(p)) - major_radius, p.select(-1, 2)}, -1);  // [...,2]
  return safe_norm(q) - minor_radius;
}

float sdf_box(const Vec3f& p, const Vec3f& size) {
  const Vec3f q{std::fabs(p.x) - size.x * 0.5f, std::fabs(p.y) - size.y * 0.5f, std::fabs(p.z) - size.z * 0.5f};
  return norm(vmax(q, Vec3f{0, 0, 0})) + std::min(std::max({q.x, q.y, q.z}), 0.f);
}

float sdf_sphere(const Vec3f& p, float radius) { return norm(p) - radius; }

float sdf_cylinder(const Vec3f& p, float radius, float height) {
  const float dr = std::hypot(p.x, p.y) - radius, dz = std::fabs(p.z) - height * 0.5f;
  return std::min(std::max(dr, dz), 0.f) + std::hypot(std::max(dr, 0.f), std::max(dz, 0.f));
}

float sdf_capsule(const Vec3f& p, float radius, float length) {
  const float half_cyl = std::max(length * 0.5f - radius, 0.f);
  return norm(Vec3f{p.x, p.y, p.z - std::clamp(p.z, -half_cyl, half_cyl)}) - radius;
}

float sdf_torus(const Vec3f& p, float major_radius, float minor_radius) {
  return std::hypot(std::hypot(p.x, p.y) - major_radius, p.z) - minor_radius;
}

// ---- meshes -----------------------------------------------------------------------------------

double winding_number(const TriMesh& mesh, const Vec3f& p) {
  validate(mesh, "hoi::geometry::winding_number: mesh");
  const Vec3d pd = to_d(p);
  double omega = 0;
  for (const auto& f : mesh.faces) omega += triangle_winding(mesh, f, pd);
  return omega / kFourPi;
}

std::vector<float> winding_numbers(const TriMesh& mesh, const std::vector<Vec3f>& points) {
  validate(mesh, "hoi::geometry::winding_numbers: mesh");
  std::vector<float> w(points.size());
  const auto grain = std::max<int64_t>(1, 65536 / std::max<int64_t>(1, mesh.faces.size()));
  at::parallel_for(0, static_cast<int64_t>(points.size()), grain, [&](int64_t begin, int64_t end) {
    for (int64_t i = begin; i < end; ++i) {
      const Vec3d p = to_d(points[i]);
      double omega = 0;
      for (const auto& f : mesh.faces) omega += triangle_winding(mesh, f, p);
      w[i] = static_cast<float>(omega / kFourPi);
    }
  });
  return w;
}

float unsigned_distance(const TriMesh& mesh, const Vec3f& p) {
  check_mesh(mesh, "unsigned_distance");
  float best = std::numeric_limits<float>::infinity();
  for (const auto& f : mesh.faces)
    best = std::min(best, point_triangle_dist2(p, mesh.vertices[f[0]], mesh.vertices[f[1]], mesh.vertices[f[2]]));
  return std::sqrt(best);
}

// ---- grid -------------------------------------------------------------------------------------

SdfGrid SdfGrid::from_mesh(const TriMesh& mesh, int resolution, float padding) {
  check_mesh(mesh, "SdfGrid::from_mesh");
  check(resolution >= 2, "hoi::geometry::SdfGrid::from_mesh: resolution = " + std::to_string(resolution) +
                             "; pass at least 2 samples per side");
  check(std::isfinite(padding) && padding >= 0,
        "hoi::geometry::SdfGrid::from_mesh: padding = " + std::to_string(padding) + " must be a finite length >= 0");
  const Aabb box = bounds(mesh.vertices);
  const Vec3f ext = box.size() + Vec3f{2 * padding, 2 * padding, 2 * padding};
  const float longest = std::max({ext.x, ext.y, ext.z});
  check(longest > 0,
        "hoi::geometry::SdfGrid::from_mesh: the mesh is a single point and padding "
        "is 0; pass a padding > 0");
  SdfGrid g;
  g.spacing = longest / static_cast<float>(resolution - 1);
  int n[3];
  for (int a = 0; a < 3; ++a) {
    n[a] = std::max(2, static_cast<int>(std::ceil(ext[a] / g.spacing - 1e-4f)) + 1);
    g.origin[a] = box.center()[a] - 0.5f * g.spacing * static_cast<float>(n[a] - 1);
  }
  g.nx = n[0];
  g.ny = n[1];
  g.nz = n[2];
  g.values.resize(static_cast<size_t>(g.nx) * g.ny * g.nz);  // [nz][ny][nx]

  const TriangleBvh bvh(mesh);
  const float inf = std::numeric_limits<float>::infinity();
  at::parallel_for(0, static_cast<int64_t>(g.ny) * g.nz, 1, [&](int64_t begin, int64_t end) {
    for (int64_t row = begin; row < end; ++row) {
      const int j = static_cast<int>(row % g.ny), k = static_cast<int>(row / g.ny);
      float prev = -1;
      for (int i = 0; i < g.nx; ++i) {
        const Vec3f p =
            g.origin + Vec3f{static_cast<float>(i), static_cast<float>(j), static_cast<float>(k)} * g.spacing;
        // Distance is 1-Lipschitz: the previous sample's distance + spacing bounds this one.
        const float bound = prev < 0 ? inf : (prev + g.spacing) * (prev + g.spacing) * 1.0001f + 1e-12f;
        float d2 = bvh.nearest_dist2(p, bound);
        if (!std::isfinite(d2)) d2 = bvh.nearest_dist2(p, inf);
        const float d = std::sqrt(d2);
        prev = d;
        g.values[static_cast<size_t>(row) * g.nx + i] = bvh.winding_number(p) >= 0.5 ? -d : d;
      }
    }
  });
  return g;
}

float SdfGrid::query(const Vec3f& p) const {
  check(nx >= 2 && ny >= 2 && nz >= 2 && values.size() == static_cast<size_t>(nx) * ny * nz,
        "hoi::geometry::SdfGrid::query: the grid is empty or its values do not match nx*ny*nz; "
        "build it with SdfGrid::from_mesh");
  const int n[3] = {nx, ny, nz};
  int i0[3];
  float t[3];
  Vec3f clamped;
  for (int a = 0; a < 3; ++a) {
    const float hi = origin[a] + spacing * static_cast<float>(n[a] - 1);
    clamped[a] = std::clamp(p[a], origin[a], hi);
    const float f = (clamped[a] - origin[a]) / spacing;
    i0[a] = std::clamp(static_cast<int>(std::floor(f)), 0, n[a] - 2);
    t[a] = std::clamp(f - static_cast<float>(i0[a]), 0.f, 1.f);
  }
  float v = 0;
  for (int corner = 0; corner < 8; ++corner) {
    const int dx = corner & 1, dy = (corner >> 1) & 1, dz = (corner >> 2) & 1;
    const float w = (dx ? t[0] : 1 - t[0]) * (dy ? t[1] : 1 - t[1]) * (dz ? t[2] : 1 - t[2]);
    v += w * at(i0[0] + dx, i0[1] + dy, i0[2] + dz);
  }
  return v + geometry::norm(p - clamped);
}

torch::Tensor SdfGrid::query(const torch::Tensor& points) const { return query(points, tensor()); }

torch::Tensor SdfGrid::query(const torch::Tensor& points, const torch::Tensor& grid) const {
  check_points(points, "SdfGrid::query");
  check(grid.dim() == 3 && grid.size(0) == nz && grid.size(1) == ny && grid.size(2) == nx && nx >= 2 && ny >= 2 &&
            nz >= 2,
        "hoi::geometry::SdfGrid::query: the grid tensor must be this grid's tensor() [nz, ny, nx] "
        "with at least 2 samples per side");
  auto out_shape = points.sizes().vec();
  out_shape.pop_back();
  auto flat = points.reshape({-1, 3});  // [M,3]
  const auto m = flat.size(0);
  if (m == 0) return torch::zeros(out_shape, points.options());
  auto lo = torch::tensor({origin.x, origin.y, origin.z}).to(points.options());                                  // [3]
  auto span = torch::tensor({spacing * (nx - 1), spacing * (ny - 1), spacing * (nz - 1)}).to(points.options());  // [3]
  auto clamped = torch::max(torch::min(flat, lo + span), lo);  // [M,3]
  auto outside = safe_norm(flat - clamped);                    // [M]
  // align_corners=true maps -1 and +1 to the first and last sample centres; the (x, y, z)
  // coordinate order indexes (W, H, D) = (nx, ny, nz).
  auto coords = ((clamped - lo) / span * 2 - 1).view({1, m, 1, 1, 3});  // [1,M,1,1,3]
  auto volume = grid.to(points.device(), points.scalar_type()).view({1, 1, nz, ny, nx});
  namespace F = torch::nn::functional;
  auto sampled = F::grid_sample(volume, coords,
                                F::GridSampleFuncOptions()
                                    .mode(torch::kBilinear)
                                    .padding_mode(torch::kBorder)
                                    .align_corners(true));  // [1,1,M,1,1]
  return (sampled.view({m}) + outside).view(out_shape);
}

torch::Tensor SdfGrid::tensor() const {
  check(values.size() == static_cast<size_t>(nx) * ny * nz,
        "hoi::geometry::SdfGrid::tensor: values has " + std::to_string(values.size()) +
            " entries but nx*ny*nz = " + std::to_string(static_cast<size_t>(nx) * ny * nz));
  return torch::from_blob(const_cast<float*>(values.data()), {nz, ny, nx}, torch::kFloat32).clone();  // [nz, ny, nx]
}

}  // namespace hoi::geometry

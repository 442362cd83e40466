// Meshes and exact signed distances of the analytic solids: primitives come from geometry/sdf.h,
// lathes (solids of revolution), slabs (extruded convex polygons) and round cones are built here.
#include "hoi/objects/solid.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <string>
#include <utility>

#include "hoi/core/error.h"
#include "hoi/geometry/sdf.h"

namespace hoi::objects {
namespace {

using geometry::Mat3f;
using geometry::TriMesh;
using geometry::Vec3f;

constexpr double kPi = 3.14159265358979323846;
// Metres by which a facet edge may cut inside a curved surface (a facet's middle lies within
// about twice that); lathe outlines themselves are exact.
constexpr double kChordError = 1e-4;

// Angle between neighbouring vertices on a circle of `radius` for the chord error above.
double step_angle(double radius) { return 2 * std::acos(1 - std::min(1.0, kChordError / radius)); }

// Vertices around a circle of `radius`: a multiple of 4 (symmetric about the axes), 12 to 128.
int segments_for(double radius) {
  const int n = static_cast<int>(std::ceil(2 * kPi / step_angle(radius)));
  return std::clamp((n + 3) / 4 * 4, 12, 128);
}

void check_positive(float v, const std::string& what) {
  check(std::isfinite(v) && v > 0,
        "hoi::objects::Solid: " + what + " = " + std::to_string(v) + " must be a positive finite length in metres");
}

// sqrt that stays finite (zero gradient) at 0, e.g. on a lathe's axis.
at::Tensor safe_sqrt(const at::Tensor& s) { return s.clamp_min(1e-24).sqrt(); }

// Revolves a lathe outline about z: the two axis end points become poles, every other outline
// point a ring of vertices; the winding follows from the solid being on the left.
TriMesh revolve(const std::vector<std::array<float, 2>>& outline) {
  TriMesh m;
  const size_t n = outline.size();
  float widest = 0;
  for (const auto& p : outline) widest = std::max(widest, p[0]);
  const int segments = segments_for(widest);
  std::vector<int32_t> first(n);  // index of the ring's (or pole's) first vertex
  for (size_t i = 0; i < n; ++i) {
    first[i] = static_cast<int32_t>(m.vertices.size());
    const auto [r, z] = outline[i];
    if (i == 0 || i + 1 == n) {
      m.vertices.push_back({0, 0, z});
      continue;
    }
    for (int j = 0; j < segments; ++j) {
      const double phi = 2 * kPi * j / segments;
      m.vertices.push_back({static_cast<float>(r * std::cos(phi)), static_cast<float>(r * std::sin(phi)), z});
    }
  }
  auto at = [&](size_t i, int j) {
    const bool pole = i == 0 || i + 1 == n;
    return pole ? first[i] : first[i] + j % segments;
  };
  for (size_t i = 0; i + 1 < n; ++i)
    for (int j = 0; j < segments; ++j) {
      const int32_t a = at(i, j), b = at(i, j + 1), c = at(i + 1, j + 1), d = at(i + 1, j);
      if (a != b) m.faces.push_back({a, b, c});
      if (c != d) m.faces.push_back({a, c, d});
    }
  return m;
}

TriMesh extrude(const std::vector<std::array<float, 2>>& polygon, float thickness) {
  TriMesh m;
  const auto n = static_cast<int32_t>(polygon.size());
  const float h = thickness / 2;
  for (const auto& [x, y] : polygon) m.vertices.push_back({x, y, -h});
  for (const auto& [x, y] : polygon) m.vertices.push_back({x, y, h});
  for (int32_t i = 1; i + 1 < n; ++i) {
    m.faces.push_back({n, n + i, n + i + 1});  // top, seen from +z counter-clockwise
    m.faces.push_back({0, i + 1, i});          // bottom
  }
  for (int32_t i = 0; i < n; ++i) {
    const int32_t j = (i + 1) % n;
    m.faces.push_back({i, j, n + j});
    m.faces.push_back({i, n + j, n + i});
  }
  return m;
}

// Outline of a round cone: the bottom sphere's arc from its south pole up to the tangent line,
// then the top sphere's arc to its north pole.
std::vector<std::array<float, 2>> round_cone_outline(float r1, float r2, float h) {
  const double b = (r1 - r2) / h, a = std::sqrt(1 - b * b);
  const double tangent = std::atan2(b, a);  // elevation of the side's outward normal
  std::vector<std::array<float, 2>> out;
  auto arc = [&](double r, double zc, double from, double to, bool include_from) {
    const int steps = std::max(2, static_cast<int>(std::ceil((to - from) / step_angle(r))));
    for (int s = include_from ? 0 : 1; s <= steps; ++s) {
      const double t = from + (to - from) * s / steps;
      out.push_back({static_cast<float>(r * std::cos(t)), static_cast<float>(zc + r * std::sin(t))});
    }
  };
  arc(r1, 0, -kPi / 2, tangent, true);
  arc(r2, h, tangent, kPi / 2, false);
  out.front()[0] = out.back()[0] = 0;  // the poles, exactly on the axis
  return out;
}

// Signed distance in 2D to the polygon whose edges run a[e] -> b[e]: q [M,2], a and b [E,2]
// -> [M]. Inside where a ray from q towards +x crosses the edges an odd number of times, so a
// lathe outline may leave out its closing edge on the axis (rays from radius > 0 never meet it).
// The nearest edge and the crossings are found without autograd over [E,M] (points along the
// fast axis: CPU loops vectorise over M); the gradient flows through the distance to the
// nearest edge only, [M].
at::Tensor polygon_sdf(const at::Tensor& q, const at::Tensor& a, const at::Tensor& b) {
  const auto e = b - a;                                        // [E,2]
  const auto inv_len2 = 1 / (e * e).sum(-1).clamp_min(1e-30);  // [E]
  at::Tensor nearest, inside;                                  // [M]
  {
    at::NoGradGuard no_grad;
    const auto qt = q.detach().t().contiguous();                                                            // [2,M]
    const auto qx = qt.slice(0, 0, 1), qy = qt.slice(0, 1, 2);                                              // [1,M]
    const auto ax = a.slice(1, 0, 1), ay = a.slice(1, 1, 2), ex = e.slice(1, 0, 1), ey = e.slice(1, 1, 2);  // [E,1]
    // Few, reused [E,M] buffers: each new one costs a pass over fresh memory.
    auto px = qx - ax, py = qy - ay;                                                // [E,M]
    auto cross = (py * (ex / at::where(ey == 0, at::ones_like(ey), ey))).add_(ax);  // x where the edge meets y = qy
    auto crossings = (ay <= qy).ne_(ay + ey <= qy).logical_and_(qx < cross);        // [E,M]
    inside = crossings.sum(0).remainder(2).eq(1);
    auto& t = cross;
    at::mul_out(t, px, ex).addcmul_(py, ey).mul_(inv_len2.unsqueeze(1)).clamp_(0, 1);
    px.addcmul_(t, ex, -1).square_();
    py.addcmul_(t, ey, -1).square_();
    nearest = px.add_(py).argmin(0);  // nearest edge, [M]
  }
  const auto an = a.index_select(0, nearest), en = e.index_select(0, nearest);  // [M,2]
  const auto pa = q - an;
  const auto t = ((pa * en).sum(-1) * inv_len2.index_select(0, nearest)).clamp(0, 1);  // [M]
  const auto dist = safe_sqrt((pa - t.unsqueeze(1) * en).square().sum(-1));            // [M]
  return at::where(inside, -dist, dist);
}

// Consecutive outline points as edges, [E,2] each, optionally closing the loop.
std::pair<at::Tensor, at::Tensor> outline_edges(const std::vector<std::array<float, 2>>& outline, bool closed,
                                                const at::TensorOptions& opts) {
  const auto n = static_cast<int64_t>(outline.size());
  const auto pts = at::from_blob(const_cast<float*>(outline[0].data()), {n, 2}, at::kFloat).to(opts, false, true);
  if (!closed) return {pts.slice(0, 0, n - 1), pts.slice(0, 1, n)};
  return {pts, at::roll(pts, -1, 0)};
}

at::Tensor round_cone_sdf(const at::Tensor& p, float r1, float r2, float h) {
  const double b = (r1 - r2) / h, a = std::sqrt(1 - b * b);
  const auto x = p.select(-1, 0), y = p.select(-1, 1), z = p.select(-1, 2);
  const auto qr = safe_sqrt(x * x + y * y);
  const auto k = -b * qr + a * z;
  const auto to_bottom = safe_sqrt(qr * qr + z * z) - r1;
  const auto to_top = safe_sqrt(qr * qr + (z - h) * (z - h)) - r2;
  const auto to_side = a * qr + b * z - r1;
  return at::where(k < 0, to_bottom, at::where(k > a * h, to_top, to_side));
}

at::Tensor lathe_sdf(const at::Tensor& p, const Solid& s) {
  const auto x = p.select(-1, 0), y = p.select(-1, 1);
  const auto q = at::stack({safe_sqrt(x * x + y * y), p.select(-1, 2)}, -1).reshape({-1, 2});  // [M,2]
  const auto [a, b] = outline_edges(s.outline, false, p.options());
  return polygon_sdf(q, a, b).view(x.sizes());
}

at::Tensor slab_sdf(const at::Tensor& p, const Solid& s) {
  const auto z = p.select(-1, 2);
  const auto [a, b] = outline_edges(s.outline, true, p.options());
  const auto in_plane = polygon_sdf(p.slice(-1, 0, 2).reshape({-1, 2}), a, b).view(z.sizes());
  const auto across = z.abs() - s.size.x / 2;
  const auto outside = safe_sqrt(in_plane.clamp_min(0).pow(2) + across.clamp_min(0).pow(2));
  return at::minimum(at::maximum(in_plane, across), at::zeros_like(z)) +
         at::where((in_plane > 0) | (across > 0), outside, at::zeros_like(z));
}

bool is_identity(const Mat3f& R) {
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      if (R.m[i][j] != (i == j ? 1.f : 0.f)) return false;
  return true;
}

// The solid's own-frame coordinates of part-frame points: R^T (p - t), as rows (p - t) R.
at::Tensor to_solid_frame(const Solid& s, const at::Tensor& p) {
  const auto t = at::tensor({s.translation.x, s.translation.y, s.translation.z}).to(p.options());
  if (is_identity(s.rotation)) return p - t;
  const auto R =
      at::from_blob(const_cast<float*>(&s.rotation.m[0][0]), {3, 3}, at::kFloat).to(p.options(), false, true);
  return at::matmul(p - t, R);
}

// Scalar versions of the shapes above, for one point.
float safe_sqrt(float s) { return std::sqrt(std::max(s, 1e-24f)); }

// The edges of an outline (closed: and the last point back to the first) with their divisions
// done: a, e = b - a, e.x / e.y (e.y = 0: e.x), 1 / |e|².
std::vector<std::array<float, 6>> polygon_edges(const std::vector<std::array<float, 2>>& pts, bool closed) {
  const size_t n = pts.size(), count = closed ? n : n - 1;
  std::vector<std::array<float, 6>> edges(count);
  for (size_t e = 0; e < count; ++e) {
    const float ax = pts[e][0], ay = pts[e][1];
    const float ex = pts[(e + 1) % n][0] - ax, ey = pts[(e + 1) % n][1] - ay;
    edges[e] = {ax, ay, ex, ey, ex / (ey == 0 ? 1.f : ey), 1 / std::max(ex * ex + ey * ey, 1e-30f)};
  }
  return edges;
}

// polygon_sdf for one point over prepared edges, with the same crossing rule and nearest-edge
// distance.
float polygon_sdf(float qx, float qy, const std::vector<std::array<float, 6>>& edges) {
  float best = std::numeric_limits<float>::infinity();
  int crossings = 0;
  for (const auto& [ax, ay, ex, ey, slope, inv_len2] : edges) {
    const float px = qx - ax, py = qy - ay;
    const float cross = py * slope + ax;
    if (((ay <= qy) != (ay + ey <= qy)) && qx < cross) ++crossings;
    const float t = std::clamp((px * ex + py * ey) * inv_len2, 0.f, 1.f);
    const float dx = px - t * ex, dy = py - t * ey;
    best = std::min(best, dx * dx + dy * dy);
  }
  const float dist = safe_sqrt(best);
  return crossings % 2 == 1 ? -dist : dist;
}

float round_cone_sdf(const Vec3f& p, float r1, float r2, float h) {
  const double bd = (r1 - r2) / h;
  const float b = static_cast<float>(bd), a = static_cast<float>(std::sqrt(1 - bd * bd));
  const float qr = safe_sqrt(p.x * p.x + p.y * p.y);
  const float k = -b * qr + a * p.z;
  if (k < 0) return safe_sqrt(qr * qr + p.z * p.z) - r1;
  if (k > a * h) return safe_sqrt(qr * qr + (p.z - h) * (p.z - h)) - r2;
  return a * qr + b * p.z - r1;
}

// Lathes and slabs over the edge table their factories build (Solid::edges).
float lathe_sdf(const Vec3f& p, const Solid& s) { return polygon_sdf(safe_sqrt(p.x * p.x + p.y * p.y), p.z, s.edges); }

float slab_sdf(const Vec3f& p, const Solid& s) {
  const float in_plane = polygon_sdf(p.x, p.y, s.edges);
  const float across = std::fabs(p.z) - s.size.x / 2;
  const float io = std::max(in_plane, 0.f), ao = std::max(across, 0.f);
  return std::min(std::max(in_plane, across), 0.f) + (in_plane > 0 || across > 0 ? safe_sqrt(io * io + ao * ao) : 0.f);
}

// One solid's distance for points already in its own frame: the tensor and the scalar overloads
// of each shape share this dispatch.
template <class P>
auto sdf_in_own_frame(const Solid& s, const P& q) {
  switch (s.kind) {
    case Solid::Kind::box: return geometry::sdf_box(q, s.size);
    case Solid::Kind::sphere: return geometry::sdf_sphere(q, s.size.x);
    case Solid::Kind::cylinder: return geometry::sdf_cylinder(q, s.size.x, s.size.y);
    case Solid::Kind::torus: return geometry::sdf_torus(q, s.size.x, s.size.y);
    case Solid::Kind::round_cone: return round_cone_sdf(q, s.size.x, s.size.y, s.size.z);
    case Solid::Kind::lathe: return lathe_sdf(q, s);
    case Solid::Kind::slab: return slab_sdf(q, s);
  }
  throw Error("hoi::objects::solid_sdf: unknown solid kind");
}

}  // namespace

torch::Tensor solid_sdf(const Solid& s, const torch::Tensor& p) {
  check(p.dim() >= 1 && p.size(-1) == 3,
        "hoi::objects::solid_sdf: points must be [..., 3], got " + std::to_string(p.dim()) + "-d");
  return sdf_in_own_frame(s, to_solid_frame(s, p));
}

Solid Solid::box(const Vec3f& size) {
  check_positive(size.x, "box size.x");
  check_positive(size.y, "box size.y");
  check_positive(size.z, "box size.z");
  Solid s;
  s.kind = Kind::box;
  s.size = size;
  return s;
}

Solid Solid::sphere(float radius) {
  check_positive(radius, "sphere radius");
  Solid s;
  s.kind = Kind::sphere;
  s.size = {radius, 0, 0};
  return s;
}

Solid Solid::cylinder(float radius, float height) {
  check_positive(radius, "cylinder radius");
  check_positive(height, "cylinder height");
  Solid s;
  s.kind = Kind::cylinder;
  s.size = {radius, height, 0};
  return s;
}

Solid Solid::torus(float major_radius, float minor_radius) {
  check_positive(minor_radius, "torus minor radius");
  check(major_radius > minor_radius, "hoi::objects::Solid: torus major radius " + std::to_string(major_radius) +
                                         " must exceed the minor radius " + std::to_string(minor_radius) +
                                         " (a ring torus)");
  Solid s;
  s.kind = Kind::torus;
  s.size = {major_radius, minor_radius, 0};
  return s;
}

Solid Solid::round_cone(float bottom_radius, float top_radius, float height) {
  check_positive(bottom_radius, "round cone bottom radius");
  check_positive(top_radius, "round cone top radius");
  check(height > std::abs(bottom_radius - top_radius),
        "hoi::objects::Solid: round cone height " + std::to_string(height) +
            " must exceed the difference of its radii (otherwise one sphere swallows the other)");
  Solid s;
  s.kind = Kind::round_cone;
  s.size = {bottom_radius, top_radius, height};
  return s;
}

Solid Solid::tube(const Vec3f& a, const Vec3f& b, float ra, float rb) {
  const Vec3f d = b - a;
  const float length = geometry::norm(d);
  Solid s = round_cone(ra, rb, length);
  const Vec3f z{0, 0, 1}, dir = d / length;
  const Vec3f axis = geometry::cross(z, dir);
  const float angle = std::atan2(geometry::norm(axis), geometry::dot(z, dir));
  s.rotation = geometry::norm(axis) > 1e-7f ? geometry::rotation_about(axis, angle)
                                            : geometry::rotation_about(geometry::Vec3f{1, 0, 0}, angle);
  s.translation = a;
  return s;
}

Solid Solid::lathe(std::vector<std::array<float, 2>> outline) {
  const size_t n = outline.size();
  check(n >= 3, "hoi::objects::Solid::lathe: the outline has " + std::to_string(n) +
                    " points; pass at least 3 (axis, rim, axis)");
  check(outline.front()[0] == 0 && outline.back()[0] == 0,
        "hoi::objects::Solid::lathe: the outline must start and end on the axis (radius 0)");
  for (size_t i = 1; i + 1 < n; ++i)
    check(outline[i][0] > 0 && std::isfinite(outline[i][1]),
          "hoi::objects::Solid::lathe: outline point " + std::to_string(i) +
              " must have a positive radius (only the two end points lie on the axis)");
  Solid s;
  s.kind = Kind::lathe;
  s.outline = std::move(outline);
  s.edges = polygon_edges(s.outline, false);
  return s;
}

Solid Solid::slab(std::vector<std::array<float, 2>> polygon, float thickness) {
  check_positive(thickness, "slab thickness");
  const size_t n = polygon.size();
  check(n >= 3, "hoi::objects::Solid::slab: the polygon has " + std::to_string(n) + " points; pass at least 3");
  for (size_t i = 0; i < n; ++i) {
    const auto& a = polygon[i];
    const auto& b = polygon[(i + 1) % n];
    const auto& c = polygon[(i + 2) % n];
    const float turn = (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]);
    check(turn > 0, "hoi::objects::Solid::slab: the polygon turns clockwise or straight at point " +
                        std::to_string((i + 1) % n) + "; pass a convex polygon, counter-clockwise");
  }
  Solid s;
  s.kind = Kind::slab;
  s.size = {thickness, 0, 0};
  s.outline = std::move(polygon);
  s.edges = polygon_edges(s.outline, true);
  return s;
}

Solid Solid::placed(const Mat3f& R, const Vec3f& t) const {
  Solid s = *this;
  s.rotation = R * rotation;
  s.translation = R * translation + t;
  return s;
}

TriMesh solid_mesh(const Solid& s) {
  TriMesh m;
  switch (s.kind) {
    case Solid::Kind::box: m = geometry::make_box(s.size); break;
    case Solid::Kind::sphere: {
      const int n = segments_for(s.size.x);
      m = geometry::make_uv_sphere(s.size.x, n / 2, n);
      break;
    }
    case Solid::Kind::cylinder: m = geometry::make_cylinder(s.size.x, s.size.y, segments_for(s.size.x)); break;
    case Solid::Kind::torus:
      m = geometry::make_torus(s.size.x, s.size.y, segments_for(s.size.x + s.size.y), segments_for(s.size.y));
      break;
    case Solid::Kind::round_cone: m = revolve(round_cone_outline(s.size.x, s.size.y, s.size.z)); break;
    case Solid::Kind::lathe: m = revolve(s.outline); break;
    case Solid::Kind::slab: m = extrude(s.outline, s.size.x); break;
  }
  return geometry::transformed(m, s.rotation, s.translation);
}

float solid_sdf(const Solid& s, const Vec3f& point) {
  return sdf_in_own_frame(s, s.rotation.transposed() * (point - s.translation));
}

float union_sdf(const std::vector<Solid>& solids, const Vec3f& point) {
  check(!solids.empty(), "hoi::objects::union_sdf: no solids; pass at least one");
  float d = solid_sdf(solids[0], point);
  for (size_t i = 1; i < solids.size(); ++i) d = std::min(d, solid_sdf(solids[i], point));
  return d;
}

PreparedSolid prepare_solid(const Solid& s) {
  Vec3f c{0, 0, 0};  // in the solid's own frame
  float r = 0;
  switch (s.kind) {
    case Solid::Kind::box: r = 0.5f * std::sqrt(s.size.x * s.size.x + s.size.y * s.size.y + s.size.z * s.size.z); break;
    case Solid::Kind::sphere: r = s.size.x; break;
    case Solid::Kind::cylinder: r = std::sqrt(s.size.x * s.size.x + 0.25f * s.size.y * s.size.y); break;
    case Solid::Kind::torus: r = s.size.x + s.size.y; break;
    case Solid::Kind::round_cone:  // the spheres at z = 0 and z = height and the cone between
      c = Vec3f{0, 0, 0.5f * s.size.z};
      r = 0.5f * s.size.z + std::max(s.size.x, s.size.y);
      break;
    case Solid::Kind::lathe:
    case Solid::Kind::slab: {
      float lo[2] = {std::numeric_limits<float>::infinity(), std::numeric_limits<float>::infinity()};
      float hi[2] = {-lo[0], -lo[1]};
      for (const auto& q : s.outline)
        for (int i = 0; i < 2; ++i) lo[i] = std::min(lo[i], q[i]), hi[i] = std::max(hi[i], q[i]);
      if (s.kind == Solid::Kind::lathe) {  // (radius, z) revolved: inside radius max|r|, z in [lo, hi]
        const float rad = std::max(std::fabs(lo[0]), std::fabs(hi[0])), half = 0.5f * (hi[1] - lo[1]);
        c = Vec3f{0, 0, 0.5f * (lo[1] + hi[1])};
        r = std::sqrt(rad * rad + half * half);
      } else {  // polygon in xy, thickness along z
        c = Vec3f{0.5f * (lo[0] + hi[0]), 0.5f * (lo[1] + hi[1]), 0};
        float far = 0;
        for (const auto& q : s.outline) far = std::max(far, (q[0] - c.x) * (q[0] - c.x) + (q[1] - c.y) * (q[1] - c.y));
        r = std::sqrt(far + 0.25f * s.size.x * s.size.x);
      }
      break;
    }
  }
  // 0.1% and 10 µm to spare for float rounding, so that the bound never exceeds the distance.
  return PreparedSolid{s.rotation * c + s.translation, r * 1.001f + 1e-5f};
}

float union_sdf_below(const std::vector<Solid>& solids, const std::vector<PreparedSolid>& prepared, const Vec3f& point,
                      float cap) {
  float d = cap;
  for (size_t i = 0; i < solids.size(); ++i) {
    const auto& s = solids[i];
    const auto& ps = prepared[i];
    const Vec3f e = point - ps.centre;
    if (std::sqrt(e.x * e.x + e.y * e.y + e.z * e.z) - ps.radius >= d) continue;
    d = std::min(d, solid_sdf(s, point));
  }
  return d;
}

torch::Tensor union_sdf(const std::vector<Solid>& solids, const torch::Tensor& points) {
  check(!solids.empty(), "hoi::objects::union_sdf: no solids; pass at least one");
  at::Tensor d = solid_sdf(solids[0], points);
  for (size_t i = 1; i < solids.size(); ++i) d = at::minimum(d, solid_sdf(solids[i], points));
  return d;
}

}  // namespace hoi::objects

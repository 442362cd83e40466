// Software rasterisation of rasterizer.h: shading happens in linear light on a supersampled
// frame (colour, inverse depth, mesh id), then outlines are found and the frame is filtered down.
#include "hoi/render/rasterizer.h"

#include <algorithm>
#include <cmath>
#include <limits>
#include <optional>
#include <string>

#include "hoi/core/error.h"
#include "hoi/render/normals.h"

namespace hoi::render {
namespace {

using geometry::cross;
using geometry::dot;
using geometry::norm;
using geometry::normalized;

constexpr float kPi = 3.14159265358979f;
constexpr float kNear = 1e-3f;  // metres; geometry closer to the eye is clipped

float radians(float deg) { return deg * kPi / 180.0f; }

float smoothstep(float a, float b, float x) {
  float t = std::clamp((x - a) / (b - a), 0.0f, 1.0f);
  return t * t * (3 - 2 * t);
}

Vec3f mix(const Vec3f& a, const Vec3f& b, float t) { return a + (b - a) * t; }

Vec3f linear(Rgb c) { return {srgb_to_linear(c.r), srgb_to_linear(c.g), srgb_to_linear(c.b)}; }

// 1, 2 or 5 times a power of ten, nearest to x.
float nice_step(float x) {
  float p = std::pow(10.0f, std::floor(std::log10(x)));
  float m = x / p;
  return p * (m < 1.5f ? 1.0f : m < 3.5f ? 2.0f : m < 7.5f ? 5.0f : 10.0f);
}

// The camera as an orthonormal basis plus the pinhole projection onto a w x h frame.
struct View {
  Vec3f eye, r, u, f;  // right, up, forward
  float focal = 1;     // pixels per unit of tan(angle)
  float cx = 0, cy = 0;

  Vec3f to_view(const Vec3f& p) const {
    Vec3f d = p - eye;
    return {dot(d, r), dot(d, u), dot(d, f)};
  }
  Vec3f dir_to_view(const Vec3f& d) const { return {dot(d, r), dot(d, u), dot(d, f)}; }
  float sx(const Vec3f& v) const { return cx + v.x / v.z * focal; }
  float sy(const Vec3f& v) const { return cy - v.y / v.z * focal; }
  Vec3f ray(float px, float py) const { return normalized(f + r * ((px - cx) / focal) - u * ((py - cy) / focal)); }
};

View make_view(const Camera& cam, int w, int h) {
  check(cam.fov_y_deg > 1 && cam.fov_y_deg < 179,
        "render: camera fov_y_deg = " + std::to_string(cam.fov_y_deg) + " is outside (1, 179)");
  Vec3f f = cam.target - cam.eye;
  check(norm(f) > 0 && std::isfinite(norm(f)),
        "render: the camera's eye and target coincide or are not finite; move the eye away");
  View v;
  v.eye = cam.eye;
  v.f = normalized(f);
  Vec3f r = cross(v.f, cam.up);
  if (!(norm(r) > 1e-6f)) r = cross(v.f, std::fabs(v.f.y) < 0.9f ? Vec3f{0, 1, 0} : Vec3f{1, 0, 0});
  v.r = normalized(r);
  v.u = cross(v.r, v.f);
  v.focal = 0.5f * h / std::tan(0.5f * radians(cam.fov_y_deg));
  v.cx = 0.5f * w;
  v.cy = 0.5f * h;
  return v;
}

void check_mesh(const TriMesh& m, size_t index) {
  const std::string name = "render: scene mesh " + std::to_string(index);
  for (const Vec3f& p : m.vertices)
    if (!(std::isfinite(p.x) && std::isfinite(p.y) && std::isfinite(p.z)))
      throw Error(name + " has a non-finite vertex; check the pose or skinning that produced it");
  const int64_t n = int64_t(m.vertices.size());
  for (size_t fi = 0; fi < m.faces.size(); ++fi)
    for (int32_t v : m.faces[fi])
      if (v < 0 || v >= n)
        throw Error(name + ": face " + std::to_string(fi) + " indexes vertex " + std::to_string(v) +
                    " but the mesh has " + std::to_string(n) + " vertices; fix the face list");
}

// The supersampled frame: linear colour, inverse view depth (0 = infinitely far) and the id of
// what covers each sample (kBackground, kGround or the mesh index).
constexpr int kBackground = -2;
constexpr int kGround = -1;
struct Frame {
  int w = 0, h = 0;
  std::vector<Vec3f> color;
  std::vector<float> inv_depth;
  std::vector<int> id;
};

// Lamps fixed to the camera, so every view is lit from the viewer's upper left.
struct Lighting {
  Vec3f key, fill, half, up;  // view-space directions; `up` is world z
  float ambient = 0.3f;
};

Vec3f shade(const Vec3f& n, const Vec3f& albedo, const Lighting& l) {
  float key = std::max(0.0f, dot(n, l.key));
  float fill = std::max(0.0f, dot(n, l.fill));
  float sky = 0.5f + 0.5f * dot(n, l.up);
  float light = l.ambient * (0.6f + 0.4f * sky) + 0.85f * key + 0.3f * fill;
  float spec = 0.06f * std::pow(std::max(0.0f, dot(n, l.half)), 40.0f);
  return albedo * light + Vec3f{spec, spec, spec};
}

struct Vert {
  Vec3f p;  // view space
  Vec3f n;  // view-space unit normal
};

// Clips a triangle to z >= kNear; returns the number of polygon vertices (0, 3 or 4).
int clip_near(const Vert in[3], Vert out[4]) {
  int n = 0;
  for (int i = 0; i < 3; ++i) {
    const Vert& a = in[i];
    const Vert& b = in[(i + 1) % 3];
    bool a_in = a.p.z >= kNear, b_in = b.p.z >= kNear;
    if (a_in) out[n++] = a;
    if (a_in != b_in) {
      float t = (kNear - a.p.z) / (b.p.z - a.p.z);
      out[n++] = {a.p + (b.p - a.p) * t, a.n + (b.n - a.n) * t};
    }
  }
  return n;
}

void raster_triangle(Frame& fr, const View& view, const Vert& v0, const Vert& v1, const Vert& v2, int id,
                     const Vec3f& albedo, const Lighting& light) {
  const float iz[3] = {1 / v0.p.z, 1 / v1.p.z, 1 / v2.p.z};
  const float x[3] = {view.sx(v0.p), view.sx(v1.p), view.sx(v2.p)};
  const float y[3] = {view.sy(v0.p), view.sy(v1.p), view.sy(v2.p)};
  const float area = (x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0]);
  if (!(std::fabs(area) > 1e-9f)) return;
  const float inv_area = 1 / area;
  int x_lo = std::max(0, int(std::floor(std::min({x[0], x[1], x[2]}))));
  int x_hi = std::min(fr.w - 1, int(std::ceil(std::max({x[0], x[1], x[2]}))));
  int y_lo = std::max(0, int(std::floor(std::min({y[0], y[1], y[2]}))));
  int y_hi = std::min(fr.h - 1, int(std::ceil(std::max({y[0], y[1], y[2]}))));
  for (int py = y_lo; py <= y_hi; ++py) {
    const float qy = py + 0.5f;
    for (int px = x_lo; px <= x_hi; ++px) {
      const float qx = px + 0.5f;
      float w0 = ((x[1] - qx) * (y[2] - qy) - (x[2] - qx) * (y[1] - qy)) * inv_area;
      float w1 = ((x[2] - qx) * (y[0] - qy) - (x[0] - qx) * (y[2] - qy)) * inv_area;
      float w2 = 1 - w0 - w1;
      if (w0 < 0 || w1 < 0 || w2 < 0) continue;
      float z = w0 * iz[0] + w1 * iz[1] + w2 * iz[2];
      size_t i = size_t(py) * fr.w + px;
      if (z <= fr.inv_depth[i]) continue;
      fr.inv_depth[i] = z;
      fr.id[i] = id;
      // Perspective-correct weights for the normal.
      Vec3f n = normalized(v0.n * (w0 * iz[0]) + v1.n * (w1 * iz[1]) + v2.n * (w2 * iz[2]));
      fr.color[i] = shade(n, albedo, light);
    }
  }
}

void draw_mesh(Frame& fr, const View& view, const TriMesh& m, int id, const Vec3f& albedo, const Lighting& light,
               float crease_deg) {
  std::vector<Vec3f> normals = corner_normals(m, crease_deg);
  std::vector<Vec3f> pv(m.vertices.size());
  for (size_t i = 0; i < pv.size(); ++i) pv[i] = view.to_view(m.vertices[i]);
  for (size_t f = 0; f < m.faces.size(); ++f) {
    const auto& t = m.faces[f];
    Vert tri[3];
    for (int k = 0; k < 3; ++k) tri[k] = {pv[t[k]], view.dir_to_view(normals[3 * f + k])};
    // Two-sided lighting: a face seen from behind is lit as if its normal pointed at the eye.
    Vec3f fn = cross(tri[1].p - tri[0].p, tri[2].p - tri[0].p);
    if (dot(fn, tri[0].p) > 0)
      for (Vert& v : tri) v.n = -v.n;
    Vert poly[4];
    int n = clip_near(tri, poly);
    for (int k = 1; k + 1 < n; ++k) raster_triangle(fr, view, poly[0], poly[k], poly[k + 1], id, albedo, light);
  }
}

// A top-down map of how much each ground point is covered by geometry close above it, blurred:
// the soft contact shadow that makes resting objects read as resting.
struct ShadowMap {
  int n = 0;
  float x0 = 0, y0 = 0, cell = 1;
  std::vector<float> v;  // [n, n], row = y

  float at(float x, float y) const {
    float gx = (x - x0) / cell - 0.5f, gy = (y - y0) / cell - 0.5f;
    int ix = int(std::floor(gx)), iy = int(std::floor(gy));
    float fx = gx - ix, fy = gy - iy;
    auto get = [&](int i, int j) { return (i < 0 || j < 0 || i >= n || j >= n) ? 0.0f : v[size_t(j) * n + i]; };
    return (get(ix, iy) * (1 - fx) + get(ix + 1, iy) * fx) * (1 - fy) +
           (get(ix, iy + 1) * (1 - fx) + get(ix + 1, iy + 1) * fx) * fy;
  }
};

void box_blur(std::vector<float>& v, int n, int radius) {
  std::vector<float> tmp(v.size());
  for (int pass = 0; pass < 2; ++pass) {
    for (int j = 0; j < n; ++j)  // rows into tmp
      for (int i = 0; i < n; ++i) {
        float s = 0;
        for (int k = std::max(0, i - radius); k <= std::min(n - 1, i + radius); ++k) s += v[size_t(j) * n + k];
        tmp[size_t(j) * n + i] = s / float(2 * radius + 1);
      }
    for (int j = 0; j < n; ++j)  // columns back into v
      for (int i = 0; i < n; ++i) {
        float s = 0;
        for (int k = std::max(0, j - radius); k <= std::min(n - 1, j + radius); ++k) s += tmp[size_t(k) * n + i];
        v[size_t(j) * n + i] = s / float(2 * radius + 1);
      }
  }
}

ShadowMap build_shadow(const Scene& scene, float ground_z, const Vec3f& centre, float half, float falloff, float blur) {
  ShadowMap sm;
  sm.n = 192;
  sm.cell = 2 * half / sm.n;
  sm.x0 = centre.x - half;
  sm.y0 = centre.y - half;
  const float inf = std::numeric_limits<float>::infinity();
  std::vector<float> height(size_t(sm.n) * sm.n, inf);
  for (const SceneMesh& sm_mesh : scene.meshes) {
    const TriMesh& m = sm_mesh.mesh;
    for (const auto& t : m.faces) {
      float x[3], y[3], h[3];
      for (int k = 0; k < 3; ++k) {
        const Vec3f& p = m.vertices[t[k]];
        x[k] = (p.x - sm.x0) / sm.cell;
        y[k] = (p.y - sm.y0) / sm.cell;
        h[k] = std::max(0.0f, p.z - ground_z);
      }
      float area = (x[1] - x[0]) * (y[2] - y[0]) - (x[2] - x[0]) * (y[1] - y[0]);
      if (!(std::fabs(area) > 1e-9f)) continue;
      int x_lo = std::max(0, int(std::floor(std::min({x[0], x[1], x[2]}))));
      int x_hi = std::min(sm.n - 1, int(std::ceil(std::max({x[0], x[1], x[2]}))));
      int y_lo = std::max(0, int(std::floor(std::min({y[0], y[1], y[2]}))));
      int y_hi = std::min(sm.n - 1, int(std::ceil(std::max({y[0], y[1], y[2]}))));
      for (int j = y_lo; j <= y_hi; ++j)
        for (int i = x_lo; i <= x_hi; ++i) {
          float qx = i + 0.5f, qy = j + 0.5f;
          float w0 = ((x[1] - qx) * (y[2] - qy) - (x[2] - qx) * (y[1] - qy)) / area;
          float w1 = ((x[2] - qx) * (y[0] - qy) - (x[0] - qx) * (y[2] - qy)) / area;
          float w2 = 1 - w0 - w1;
          if (w0 < 0 || w1 < 0 || w2 < 0) continue;
          float& cur = height[size_t(j) * sm.n + i];
          cur = std::min(cur, w0 * h[0] + w1 * h[1] + w2 * h[2]);
        }
    }
  }
  sm.v.resize(height.size());
  for (size_t i = 0; i < height.size(); ++i) sm.v[i] = height[i] == inf ? 0.0f : std::exp(-height[i] / falloff);
  box_blur(sm.v, sm.n, std::max(1, int(std::lround(blur / sm.cell))));
  return sm;
}

// Coverage of a pixel footprint `fp` wide by grid lines `2 hw` wide every `spacing` metres.
float grid_coverage(float x, float spacing, float hw, float fp) {
  if (fp >= spacing) return 2 * hw / spacing;
  float u = x / spacing;
  float d = std::fabs(u - std::round(u)) * spacing;
  float lo = std::max(-hw, d - 0.5f * fp), hi = std::min(hw, d + 0.5f * fp);
  return hi > lo ? (hi - lo) / fp : 0.0f;
}

void draw_background_and_ground(Frame& fr, const View& view, const Camera& cam, const RenderOptions& o, float ground_z,
                                const ShadowMap* shadow) {
  const Vec3f top = linear(o.background_top), bottom = linear(o.background_bottom);
  const Vec3f ground = linear(o.ground_color);
  const float dist = norm(cam.target - cam.eye);
  const float spacing = o.grid_spacing > 0 ? o.grid_spacing : nice_step(0.15f * dist);
  const float hw = 0.012f * spacing;
  const float fade_in = 0.6f * dist, fade_out = 1.5f * dist;
  const bool ground_visible = o.ground && view.eye.z > ground_z;
  for (int py = 0; py < fr.h; ++py) {
    const Vec3f bg = mix(top, bottom, (py + 0.5f) / fr.h);
    for (int px = 0; px < fr.w; ++px) {
      size_t i = size_t(py) * fr.w + px;
      fr.color[i] = bg;
      fr.inv_depth[i] = 0;
      fr.id[i] = kBackground;
      if (!ground_visible) continue;
      Vec3f d = view.ray(px + 0.5f, py + 0.5f);
      if (!(d.z < -1e-6f)) continue;
      float t = (ground_z - view.eye.z) / d.z;
      Vec3f hit = view.eye + d * t;
      float alpha = 1 - smoothstep(fade_in, fade_out, std::hypot(hit.x - cam.target.x, hit.y - cam.target.y));
      if (alpha <= 0) continue;
      float fp = t / view.focal / std::max(-d.z, 0.15f);
      float line = std::max(grid_coverage(hit.x, spacing, hw, fp), grid_coverage(hit.y, spacing, hw, fp));
      Vec3f g = ground * (1 - 0.15f * line);
      if (shadow) g = g * (1 - 0.55f * shadow->at(hit.x, hit.y));
      fr.color[i] = mix(bg, g, alpha);
      fr.inv_depth[i] = 1 / (t * dot(d, view.f));
      fr.id[i] = kGround;
    }
  }
}

// Darkens mesh samples on the near side of a silhouette or of a depth jump within one mesh.
void draw_outlines(Frame& fr, int radius) {
  std::vector<uint8_t> edge(fr.color.size(), 0);
  for (int y = 0; y < fr.h; ++y)
    for (int x = 0; x < fr.w; ++x) {
      size_t i = size_t(y) * fr.w + x;
      if (fr.id[i] < 0) continue;
      for (int axis = 0; axis < 2 && !edge[i]; ++axis)
        for (int s = 1; s <= radius && !edge[i]; ++s) {
          int ax = axis == 0 ? x - s : x, ay = axis == 0 ? y : y - s;
          int bx = axis == 0 ? x + s : x, by = axis == 0 ? y : y + s;
          if (ax < 0 || ay < 0 || bx >= fr.w || by >= fr.h) continue;
          size_t a = size_t(ay) * fr.w + ax, b = size_t(by) * fr.w + bx;
          bool silhouette = (fr.id[a] != fr.id[i] && fr.inv_depth[a] < fr.inv_depth[i]) ||
                            (fr.id[b] != fr.id[i] && fr.inv_depth[b] < fr.inv_depth[i]);
          bool crease = fr.id[a] == fr.id[i] && fr.id[b] == fr.id[i] &&
                        fr.inv_depth[a] + fr.inv_depth[b] - 2 * fr.inv_depth[i] < -0.01f * s * fr.inv_depth[i];
          if (silhouette || crease) edge[i] = 1;
        }
    }
  for (size_t i = 0; i < edge.size(); ++i)
    if (edge[i]) fr.color[i] = fr.color[i] * 0.3f;
}

Camera default_camera(float aspect, const ViewOptions& view) {
  Aabb box{{-0.1f, -0.1f, 0.0f}, {0.1f, 0.1f, 0.2f}};
  return frame_camera(box, aspect, view);
}

}  // namespace

bool has_vertices(const Scene& scene) {
  for (const SceneMesh& m : scene.meshes)
    if (!m.mesh.vertices.empty()) return true;
  return false;
}

Aabb scene_bounds(const Scene& scene) {
  const float inf = std::numeric_limits<float>::infinity();
  Aabb box{{inf, inf, inf}, {-inf, -inf, -inf}};
  for (const SceneMesh& m : scene.meshes)
    for (const Vec3f& p : m.mesh.vertices) {
      box.lo = geometry::vmin(box.lo, p);
      box.hi = geometry::vmax(box.hi, p);
    }
  check(has_vertices(scene), "scene_bounds: the scene holds no vertices; pass at least one non-empty mesh");
  return box;
}

Aabb scene_bounds(const std::vector<Scene>& scenes) {
  std::optional<Aabb> box;
  for (const Scene& s : scenes) {
    if (!has_vertices(s)) continue;
    Aabb b = scene_bounds(s);
    box = box ? Aabb{geometry::vmin(box->lo, b.lo), geometry::vmax(box->hi, b.hi)} : b;
  }
  check(box.has_value(), "scene_bounds: the scenes hold no vertices; pass at least one non-empty mesh");
  return *box;
}

Camera frame_camera(const Aabb& box, float aspect, const ViewOptions& view) {
  check(aspect > 0 && view.fov_y_deg > 1 && view.fov_y_deg < 179 && view.margin > 0,
        "frame_camera: aspect must be > 0, fov_y_deg in (1, 179) and margin > 0");
  const float az = radians(view.azimuth_deg), el = radians(view.elevation_deg);
  const Vec3f back{std::cos(el) * std::cos(az), std::cos(el) * std::sin(az), std::sin(el)};
  Camera cam;
  cam.fov_y_deg = view.fov_y_deg;
  // Looking straight down or up, "up" on the picture is the horizontal viewing direction.
  cam.up = std::fabs(std::sin(el)) > 0.999f ? Vec3f{-std::cos(az), -std::sin(az), 0} : Vec3f{0, 0, 1};
  const Vec3f f = -back;
  const Vec3f r = normalized(cross(f, cam.up)), u = cross(r, f);
  const float tan_v = std::tan(0.5f * radians(view.fov_y_deg)) / view.margin, tan_h = tan_v * aspect;
  const Vec3f c = box.center();
  // Smallest distance d with every corner inside the frustum: |x| <= tan (d + z) per axis.
  float d = 0;
  for (int k = 0; k < 8; ++k) {
    Vec3f corner{(k & 1) ? box.hi.x : box.lo.x, (k & 2) ? box.hi.y : box.lo.y, (k & 4) ? box.hi.z : box.lo.z};
    Vec3f rel = corner - c;
    float x = dot(rel, r), y = dot(rel, u), z = dot(rel, f);
    d = std::max({d, std::fabs(x) / tan_h - z, std::fabs(y) / tan_v - z});
  }
  d = std::max(d, 0.05f);
  cam.target = c;
  cam.eye = c + back * d;
  return cam;
}

Image render(const Scene& scene, const Camera& camera, const RenderOptions& o) {
  check(o.width > 0 && o.height > 0 && o.width <= 8192 && o.height <= 8192 && o.supersample >= 1 && o.supersample <= 8,
        "render: options need width and height in [1, 8192] and supersample in [1, 8]");
  for (size_t i = 0; i < scene.meshes.size(); ++i) check_mesh(scene.meshes[i].mesh, i);
  const int ss = o.supersample;
  Frame fr;
  fr.w = o.width * ss;
  fr.h = o.height * ss;
  fr.color.resize(size_t(fr.w) * fr.h);
  fr.inv_depth.resize(fr.color.size());
  fr.id.resize(fr.color.size());
  const View view = make_view(camera, fr.w, fr.h);

  float ground_z = 0;
  if (o.ground_z) {
    ground_z = *o.ground_z;
  } else if (has_vertices(scene)) {
    ground_z = scene_bounds(scene).lo.z;
  }
  const float dist = norm(camera.target - camera.eye);
  ShadowMap shadow;
  const bool with_shadow = o.ground && o.shadow && has_vertices(scene);
  if (with_shadow) shadow = build_shadow(scene, ground_z, camera.target, 0.6f * dist, 0.12f * dist, 0.02f * dist);
  draw_background_and_ground(fr, view, camera, o, ground_z, with_shadow ? &shadow : nullptr);

  Lighting light;
  light.key = normalized(Vec3f{-0.45f, 0.65f, -0.6f});
  light.fill = normalized(Vec3f{0.7f, -0.1f, -0.5f});
  light.half = normalized(light.key + Vec3f{0, 0, -1});
  light.up = view.dir_to_view({0, 0, 1});
  light.ambient = o.ambient;
  for (size_t i = 0; i < scene.meshes.size(); ++i)
    draw_mesh(fr, view, scene.meshes[i].mesh, int(i), linear(scene.meshes[i].color), light, o.crease_angle_deg);
  if (o.outline) draw_outlines(fr, ss);

  Image out(o.width, o.height);
  const float norm_ss = 1.0f / float(ss * ss);
  for (int y = 0; y < o.height; ++y)
    for (int x = 0; x < o.width; ++x) {
      Vec3f s{0, 0, 0};
      for (int j = 0; j < ss; ++j)
        for (int i = 0; i < ss; ++i) s += fr.color[size_t(y * ss + j) * fr.w + x * ss + i];
      s *= norm_ss;
      out.set(x, y, {linear_to_srgb(s.x), linear_to_srgb(s.y), linear_to_srgb(s.z)});
    }
  return out;
}

Image render(const Scene& scene, const RenderOptions& options, const ViewOptions& view) {
  const float aspect = float(options.width) / float(std::max(1, options.height));
  Camera cam = has_vertices(scene) ? frame_camera(scene_bounds(scene), aspect, view) : default_camera(aspect, view);
  return render(scene, cam, options);
}

}  // namespace hoi::render

// Corner, vertex and crease-split normals of normals.h.
#include "hoi/render/normals.h"

#include <algorithm>
#include <cmath>

namespace hoi::render {
namespace {

using geometry::cross;
using geometry::dot;
using geometry::norm;
using geometry::normalized;

const Vec3f kUp{0.0f, 0.0f, 1.0f};

Vec3f unit_or_up(const Vec3f& v) { return norm(v) > 0 ? normalized(v) : kUp; }

}  // namespace

std::vector<Vec3f> corner_normals(const TriMesh& m, float crease_deg) {
  const size_t nf = m.faces.size(), nv = m.vertices.size();
  std::vector<Vec3f> area_n(nf), unit(nf), out(3 * nf);
  for (size_t f = 0; f < nf; ++f) {
    const auto& t = m.faces[f];
    area_n[f] = cross(m.vertices[t[1]] - m.vertices[t[0]], m.vertices[t[2]] - m.vertices[t[0]]);
    unit[f] = unit_or_up(area_n[f]);
  }
  if (crease_deg <= 0) {
    for (size_t f = 0; f < nf; ++f) out[3 * f] = out[3 * f + 1] = out[3 * f + 2] = unit[f];
    return out;
  }
  std::vector<int32_t> start(nv + 1, 0), list(3 * nf);  // vertex -> faces, compressed rows
  for (const auto& t : m.faces)
    for (int32_t v : t) ++start[v + 1];
  for (size_t v = 0; v < nv; ++v) start[v + 1] += start[v];
  std::vector<int32_t> next(start.begin(), start.end() - 1);
  for (size_t f = 0; f < nf; ++f)
    for (int32_t v : m.faces[f]) list[next[v]++] = int32_t(f);
  const float cos_crease = std::cos(std::min(crease_deg, 180.0f) * 3.14159265f / 180.0f) - 1e-6f;
  for (size_t f = 0; f < nf; ++f)
    for (int k = 0; k < 3; ++k) {
      const int32_t v = m.faces[f][k];
      Vec3f s{0, 0, 0};
      for (int32_t j = start[v]; j < start[v + 1]; ++j)
        if (dot(unit[f], unit[list[j]]) >= cos_crease) s += area_n[list[j]];
      out[3 * f + k] = norm(s) > 0 ? normalized(s) : unit[f];
    }
  return out;
}

std::vector<Vec3f> smooth_normals(const std::vector<Vec3f>& vertices,
                                  const std::vector<std::array<int32_t, 3>>& faces) {
  std::vector<Vec3f> n(vertices.size(), Vec3f{0, 0, 0});
  for (const auto& t : faces) {
    Vec3f c = cross(vertices[t[1]] - vertices[t[0]], vertices[t[2]] - vertices[t[0]]);
    for (int32_t v : t) n[v] += c;
  }
  for (Vec3f& v : n) v = unit_or_up(v);
  return n;
}

ShadedMesh split_at_creases(const TriMesh& m, float crease_deg) {
  const std::vector<Vec3f> corners = corner_normals(m, crease_deg);
  ShadedMesh out;
  out.indices.reserve(3 * m.faces.size());
  std::vector<std::vector<uint32_t>> copies(m.vertices.size());  // new vertices of each old one
  for (size_t f = 0; f < m.faces.size(); ++f)
    for (int k = 0; k < 3; ++k) {
      const int32_t v = m.faces[f][k];
      const Vec3f& n = corners[3 * f + k];
      auto same = std::find_if(copies[v].begin(), copies[v].end(),
                               [&](uint32_t c) { return dot(out.normals[c], n) > 0.9999f; });
      if (same != copies[v].end()) {
        out.indices.push_back(*same);
        continue;
      }
      copies[v].push_back(uint32_t(out.positions.size()));
      out.indices.push_back(uint32_t(out.positions.size()));
      out.positions.push_back(m.vertices[v]);
      out.normals.push_back(n);
    }
  return out;
}

}  // namespace hoi::render

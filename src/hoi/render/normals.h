// Shading normals shared by the rasteriser and the .glb writer: smooth across gentle bends,
// hard across creases, so hands look round and boxes keep their edges.
#pragma once
#include <array>
#include <cstdint>
#include <vector>

#include "hoi/geometry/mesh.h"

namespace hoi::render {

using geometry::TriMesh;
using geometry::Vec3f;

// One unit normal per face corner ([3 F], corner k of face f at 3 f + k): the area-weighted mean
// of the faces around the corner's vertex that meet face f at less than crease_deg
// (0 = flat shading, 180 = smooth everywhere). Degenerate faces get (0, 0, 1).
std::vector<Vec3f> corner_normals(const TriMesh& mesh, float crease_deg);

// Area-weighted unit vertex normals of `vertices` under `faces`; (0, 0, 1) where undefined.
std::vector<Vec3f> smooth_normals(const std::vector<Vec3f>& vertices, const std::vector<std::array<int32_t, 3>>& faces);

// The mesh with a vertex for each distinct (position, corner normal) pair, ready for a vertex
// buffer: a box gets 24 vertices, a sphere keeps its own.
struct ShadedMesh {
  std::vector<Vec3f> positions;
  std::vector<Vec3f> normals;
  std::vector<uint32_t> indices;  // [3 F]
};
ShadedMesh split_at_creases(const TriMesh& mesh, float crease_deg);

}  // namespace hoi::render

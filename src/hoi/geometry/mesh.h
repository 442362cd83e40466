// Triangle meshes and what the object library and renderers need of them: normals, area-weighted
// surface sampling, farthest-point sampling, bounds, rigid transforms and procedural primitives.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

#include "hoi/geometry/rigid.h"

namespace hoi::geometry {

struct TriMesh {
  std::vector<Vec3f> vertices;                // metres
  std::vector<std::array<int32_t, 3>> faces;  // counter-clockwise seen from outside
};

struct Aabb {
  Vec3f lo, hi;
  Vec3f size() const { return hi - lo; }
  Vec3f center() const { return (lo + hi) * 0.5f; }
};

Aabb bounds(const std::vector<Vec3f>& points);
std::vector<Vec3f> face_normals(const TriMesh& mesh);    // unit, one per face
std::vector<Vec3f> vertex_normals(const TriMesh& mesh);  // unit, area-weighted face average
double surface_area(const TriMesh& mesh);
// Throws hoi::Error naming `what` when faces index outside the vertices or values are not finite.
void validate(const TriMesh& mesh, const std::string& what);

TriMesh transformed(const TriMesh& mesh, const Mat3f& R, const Vec3f& t);  // x' = R x + t
TriMesh scaled(const TriMesh& mesh, const Vec3f& s);                       // per-axis scale
TriMesh merged(const std::vector<TriMesh>& meshes);
// Edges used by exactly one face, as (a, b) in that face's winding order, after welding vertices
// at the same position (texture seams are not holes); indices are the first vertex at a position.
std::vector<std::array<int32_t, 2>> boundary_edges(const TriMesh& mesh);

struct SurfaceSamples {
  std::vector<Vec3f> points;
  std::vector<Vec3f> normals;  // face normal of the sampled triangle
  std::vector<int32_t> face;   // index of the sampled triangle
};
// n points, uniform over the surface area, reproducible for a seed.
SurfaceSamples sample_surface(const TriMesh& mesh, int n, uint64_t seed);
// Indices of k points chosen by farthest-point sampling, starting from points[start].
std::vector<int32_t> farthest_point_sampling(const std::vector<Vec3f>& points, int k, int start = 0);

// Procedural primitives, centred at the origin, closed and outward-oriented.
// `rings`: latitude bands from pole to pole for the sphere and ellipsoid, per hemispherical cap
// for the capsule (whose cylindrical part adds one band).
TriMesh make_box(const Vec3f& size);  // full extents
TriMesh make_uv_sphere(float radius, int rings, int segments);
TriMesh make_ellipsoid(const Vec3f& radii, int rings, int segments);
TriMesh make_cylinder(float radius, float height, int segments);            // axis z, capped
TriMesh make_capsule(float radius, float length, int rings, int segments);  // axis z, total length
TriMesh make_torus(float major_radius, float minor_radius, int major_segments, int minor_segments);  // in xy

}  // namespace hoi::geometry

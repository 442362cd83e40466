// Signed distance (negative inside) and inside tests: analytic for primitives, generalised
// winding numbers for meshes that need not be watertight, and a precomputed grid with trilinear
// lookup that stays differentiable in the query points (for penetration and contact losses).
#pragma once
#include <torch/types.h>

#include <string>
#include <vector>

#include "hoi/geometry/mesh.h"

namespace hoi::geometry {

// Analytic signed distances in the primitive's own frame (as made by make_* in mesh.h).
// Batched and differentiable: points [...,3] -> [...].
torch::Tensor sdf_box(const torch::Tensor& p, const Vec3f& size);
torch::Tensor sdf_sphere(const torch::Tensor& p, float radius);
torch::Tensor sdf_cylinder(const torch::Tensor& p, float radius, float height);  // axis z
torch::Tensor sdf_capsule(const torch::Tensor& p, float radius, float length);   // axis z
torch::Tensor sdf_torus(const torch::Tensor& p, float major_radius, float minor_radius);
// Scalar versions for CPU-side checks.
float sdf_box(const Vec3f& p, const Vec3f& size);
float sdf_sphere(const Vec3f& p, float radius);
float sdf_cylinder(const Vec3f& p, float radius, float height);
float sdf_capsule(const Vec3f& p, float radius, float length);
float sdf_torus(const Vec3f& p, float major_radius, float minor_radius);

// Generalised winding number (Jacobson et al. 2013): ~1 inside, ~0 outside, ~0.5 on the surface,
// robust to holes and open boundaries (the Utah teapot is not watertight).
double winding_number(const TriMesh& mesh, const Vec3f& p);
std::vector<float> winding_numbers(const TriMesh& mesh, const std::vector<Vec3f>& points);
// Distance from p to the nearest point of the mesh surface.
float unsigned_distance(const TriMesh& mesh, const Vec3f& p);

// A signed distance sampled on a regular grid; outside the grid the distance grows with the
// distance to the grid box, so queries far away are positive and point back towards the object.
struct SdfGrid {
  Vec3f origin;       // position of voxel (0,0,0)'s centre
  float spacing = 0;  // metres between samples
  int nx = 0, ny = 0, nz = 0;
  std::vector<float> values;  // [nz][ny][nx], x fastest

  // Samples mesh on a grid covering its bounds plus `padding` metres, `resolution` samples along
  // the longest side; sign from the winding number (inside where >= 0.5).
  static SdfGrid from_mesh(const TriMesh& mesh, int resolution, float padding);
  float at(int i, int j, int k) const { return values[(static_cast<size_t>(k) * ny + j) * nx + i]; }
  float query(const Vec3f& p) const;  // trilinear
  // Batched trilinear lookup, differentiable in points: [...,3] -> [...].
  torch::Tensor query(const torch::Tensor& points) const;
  // The same with a cached tensor() (moved to any device or dtype once by the caller).
  torch::Tensor query(const torch::Tensor& points, const torch::Tensor& grid) const;
  // The grid as a tensor [nz, ny, nx] (cached by callers that query often).
  torch::Tensor tensor() const;
};

}  // namespace hoi::geometry

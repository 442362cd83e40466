// The analytic solids that procedural objects are unions of: each has an exact signed distance
// (LibTorch, differentiable) and a triangle mesh whose vertices lie on that same surface.
#pragma once
#include <torch/types.h>

#include <array>
#include <vector>

#include "hoi/geometry/mesh.h"
#include "hoi/geometry/rigid.h"

namespace hoi::objects {

struct Solid {
  enum class Kind {
    box,         // size = full extents, centred
    sphere,      // size.x = radius
    cylinder,    // size = (radius, height), axis z, centred
    torus,       // size = (major radius, minor radius), in the xy-plane
    round_cone,  // size = (bottom radius, top radius, height): spheres at z = 0 and z = height
                 // joined by their common tangent cone (a capsule when the radii are equal)
    lathe,       // outline = (radius, z) from the axis round to the axis, revolved about z
    slab,        // outline = convex polygon in xy (counter-clockwise), size.x = thickness along z
  };
  Kind kind = Kind::box;
  geometry::Vec3f size;
  std::vector<std::array<float, 2>> outline;  // lathe and slab only
  geometry::Mat3f rotation;                   // solid frame -> part frame
  geometry::Vec3f translation;                // solid frame -> part frame
  // lathe and slab: the outline's edges with the divisions of the distance done (a, e = b - a,
  // e.x / e.y (e.y = 0: e.x), 1 / |e|²), built by lathe() and slab() for the plain float queries
  std::vector<std::array<float, 6>> edges;

  static Solid box(const geometry::Vec3f& size);
  static Solid sphere(float radius);
  static Solid cylinder(float radius, float height);
  static Solid torus(float major_radius, float minor_radius);
  static Solid round_cone(float bottom_radius, float top_radius, float height);
  // A round cone from point a (radius ra) to point b (radius rb), in the part frame.
  static Solid tube(const geometry::Vec3f& a, const geometry::Vec3f& b, float ra, float rb);
  // The outline runs from a point on the axis (radius 0) to another, with the solid on its left
  // in the (radius, z) plane: up the outside, back down the inside of a hollow vessel.
  static Solid lathe(std::vector<std::array<float, 2>> outline);
  static Solid slab(std::vector<std::array<float, 2>> polygon, float thickness);

  // This solid moved by (R, t) in the part frame: x' = R x + t after its current placement.
  Solid placed(const geometry::Mat3f& R, const geometry::Vec3f& t) const;
  Solid moved(const geometry::Vec3f& t) const { return placed(geometry::Mat3f{}, t); }
};

// The solid's surface as a closed, outward-wound mesh in the part frame.
geometry::TriMesh solid_mesh(const Solid& solid);
// Signed distance of one solid, points in the part frame: [..., 3] -> [...], exact.
torch::Tensor solid_sdf(const Solid& solid, const torch::Tensor& points);
// Signed distance of a union of solids (min over them; negative inside), points in the part
// frame: [..., 3] -> [...], in the points' dtype and device, differentiable in the points.
torch::Tensor union_sdf(const std::vector<Solid>& solids, const torch::Tensor& points);
// The same two for one point in plain float arithmetic (no LibTorch): the values of the tensor
// versions to float rounding, for queries too many and too small to pay for tensor operations.
float solid_sdf(const Solid& solid, const geometry::Vec3f& point);
float union_sdf(const std::vector<Solid>& solids, const geometry::Vec3f& point);

// What many queries of one solid reuse: a sphere that holds the whole solid, in the part frame
// (its distance from a point is a lower bound of the solid's signed distance there).
struct PreparedSolid {
  geometry::Vec3f centre;
  float radius = 0;
};
PreparedSolid prepare_solid(const Solid& solid);
// min(union_sdf(solids, point), cap): the union's exact value where it is below cap, and cap
// elsewhere, skipping each solid whose bounding sphere (prepared[i] of solids[i]) is no nearer
// than the least distance so far: most solids of a far point are never evaluated.
float union_sdf_below(const std::vector<Solid>& solids, const std::vector<PreparedSolid>& prepared,
                      const geometry::Vec3f& point, float cap);

}  // namespace hoi::objects

// An object of the library: canonical part meshes, 1024 surface points with normals and part
// labels, a signed distance per part, and ARCTIC's articulation (the top part turns about z).
#pragma once
#include <torch/types.h>

#include <array>
#include <functional>
#include <limits>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "hoi/geometry/mesh.h"
#include "hoi/geometry/rigid.h"
#include "hoi/geometry/sdf.h"
#include "hoi/objects/solid.h"

namespace hoi::objects {

enum class Category { rigid, articulated };
const char* to_string(Category category);  // "rigid" | "articulated"

// One rigid part in the object's canonical frame (metres). Its signed distance is the union of
// `solids` when there are any (exact), else a grid sampled from `mesh` (winding-number sign).
struct Part {
  std::string name;           // "bottom", or "top" for the moving part of an articulated object
  geometry::TriMesh mesh;     // outward-wound; for solids, the merged solid meshes (make_part)
  std::vector<Solid> solids;  // empty for scanned meshes (bunny, teapot)
};

// A part made of solids, its mesh the merged solid meshes (in order).
Part make_part(std::string name, std::vector<Solid> solids);

// What a catalogue entry defines; Object derives the samples, bounds and rest height from it.
struct ObjectDefinition {
  std::string name;
  Category category = Category::rigid;
  std::string description;                        // one line a person would say
  std::vector<Part> parts;                        // "bottom", then "top" when articulated
  std::array<float, 2> articulation_range{0, 0};  // radians, [min, max]; {0, 0} when rigid
  geometry::Mat3f rest_rotation;                  // canonical -> world (z up) standing on a table
};

// Builds the grid of every part without solids, in part order (one entry per such part). The
// library passes one that reads and writes its disk cache; Object calls it once, on first need.
using GridSource = std::function<std::vector<geometry::SdfGrid>(const ObjectDefinition&)>;
// A GridSource without a cache: SdfGrid::from_mesh at `resolution` samples on the longest side.
GridSource build_grids(int resolution, float padding);

struct PosedPoints {
  torch::Tensor points;   // [B, P, 3] world
  torch::Tensor normals;  // [B, P, 3] unit
};

// Rotation of the top part by the articulation angle: about the axis (0, 0, -1), i.e. a
// clockwise turn about +z. [B] -> [B, 3, 3] (differentiable), and the scalar version.
torch::Tensor articulation_rotation(const torch::Tensor& angle);
geometry::Mat3f articulation_rotation(float angle);

class Object {
 public:
  static constexpr int kNumPoints = 1024;

  // Checks the definition (part names, meshes, range) and samples the surface points; grids for
  // mesh parts are built by `grids` on the first signed-distance query (or prepare_sdf()).
  Object(ObjectDefinition definition, GridSource grids);
  Object(const Object&) = delete;
  Object& operator=(const Object&) = delete;

  const std::string& name() const { return def_.name; }
  Category category() const { return def_.category; }
  bool articulated() const { return def_.category == Category::articulated; }
  const std::string& description() const { return def_.description; }
  const std::vector<Part>& parts() const { return def_.parts; }
  // Index of the part called `name`; throws hoi::Error listing the parts.
  int part_index(const std::string& name) const;
  std::array<float, 2> articulation_range() const { return def_.articulation_range; }
  const ObjectDefinition& definition() const { return def_; }

  // Canonical bounds of all parts at angle 0, and the size standing on the table:
  // world extents (x, y, z = height) after rest_rotation.
  const geometry::Aabb& canonical_bounds() const { return canonical_bounds_; }
  geometry::Vec3f rest_size() const { return rest_size_; }
  // At rest the world pose is (angle 0, rest_rotation, (0, 0, rest_height)): upright, lowest point
  // on the support plane z = 0.
  const geometry::Mat3f& rest_rotation() const { return def_.rest_rotation; }
  float rest_height() const { return rest_height_; }

  // Canonical surface samples (farthest-point sampled from a dense area-weighted sample), none
  // hidden inside a solid or, at any angle of the range, inside the other part.
  const torch::Tensor& points() const { return points_; }            // [P, 3] float32
  const torch::Tensor& normals() const { return normals_; }          // [P, 3] unit, outward
  const torch::Tensor& point_parts() const { return point_parts_; }  // [P] int64 part index

  // Part meshes for one pose: the top turned by `angle`, then x_world = R x + t.
  std::vector<geometry::TriMesh> posed_meshes(float angle, const geometry::Mat3f& R, const geometry::Vec3f& t) const;
  std::vector<geometry::TriMesh> rest_meshes(float angle = 0) const;

  // Surface samples for a batch of poses: angle [B], R [B, 3, 3], t [B, 3] -> [B, P, 3] each,
  // on the pose tensors' device and in their dtype, differentiable in the pose.
  PosedPoints posed_points(const torch::Tensor& angle, const torch::Tensor& R, const torch::Tensor& t) const;
  // Signed distance (metres, negative inside) of world points [B, N, 3] to the object posed by
  // angle [B], R [B, 3, 3], t [B, 3] -> [B, N]: the minimum over the parts, the top queried after
  // undoing the articulation. Differentiable in the points and the pose.
  torch::Tensor sdf(const torch::Tensor& points, const torch::Tensor& angle, const torch::Tensor& R,
                    const torch::Tensor& t) const;
  // The same for canonical points [B, N, 3] and angle [B].
  torch::Tensor sdf_canonical(const torch::Tensor& points, const torch::Tensor& angle) const;
  // sdf() without autograd, in plain float loops over the points: the same values to float
  // rounding, several times faster for the many small queries of the code search. CPU float32
  // tensors only (others throw); not differentiable. With a `cap`, distances at or above it come
  // back as cap, and the solids of an analytic part that cannot come nearer are not evaluated.
  torch::Tensor sdf_values(const torch::Tensor& points, const torch::Tensor& angle, const torch::Tensor& R,
                           const torch::Tensor& t, float cap = std::numeric_limits<float>::infinity()) const;
  // sdf_values for points of different poses: world points [M, 3], point m posed as frame
  // pose[m] (int64, into angle [B], R [B, 3, 3], t [B, 3]) -> [M]. CPU float32 as sdf_values.
  torch::Tensor sdf_values_at(const torch::Tensor& points, const torch::Tensor& pose, const torch::Tensor& angle,
                              const torch::Tensor& R, const torch::Tensor& t,
                              float cap = std::numeric_limits<float>::infinity()) const;
  // posed_points().points of the samples `index` ([I] int64 into points()) without autograd, in
  // plain float loops: [B, I, 3]. CPU float32 as sdf_values.
  torch::Tensor posed_points_values(const torch::Tensor& index, const torch::Tensor& angle, const torch::Tensor& R,
                                    const torch::Tensor& t) const;
  // One part's signed distance for points in that part's canonical frame: [..., 3] -> [...].
  torch::Tensor part_sdf(int part, const torch::Tensor& points) const;

  // Builds the grids of mesh parts now (no-op for analytic objects); thread-safe.
  void prepare_sdf() const;
  // True when every part has an analytic signed distance (no grid).
  bool analytic() const;

 private:
  struct Grids;
  struct PosedQuery;     // sdf_values' per-point kernel
  Grids& grids() const;  // built on first call

  ObjectDefinition def_;
  geometry::Aabb canonical_bounds_;
  geometry::Vec3f rest_size_;
  float rest_height_ = 0;
  torch::Tensor points_, normals_, point_parts_;
  torch::Tensor top_mask_;  // [P, 1] bool, points of the top part

  std::vector<std::vector<PreparedSolid>> prepared_solids_;  // per part, per solid (PosedQuery's early outs)
  GridSource grid_source_;
  mutable std::once_flag grids_once_;
  mutable std::shared_ptr<Grids> grids_;
};

}  // namespace hoi::objects

// Object: checks a definition, samples its surface points once, and poses parts, points and
// signed distances for batches of (articulation angle, rotation, translation).
#include "hoi/objects/object.h"

#include <ATen/ATen.h>
#include <torch/csrc/autograd/autograd.h>

#include <algorithm>
#include <cmath>
#include <initializer_list>
#include <limits>
#include <map>
#include <optional>
#include <string>
#include <utility>

#include "hoi/core/error.h"

namespace hoi::objects {

using geometry::Aabb;
using geometry::Mat3f;
using geometry::TriMesh;
using geometry::Vec3f;

namespace {

constexpr int kDenseSamples = 8192;    // area-weighted candidates before farthest-point sampling
constexpr float kOnSurface = 2.5e-4f;  // |sdf| of a kept candidate: facets are within 0.1 mm
constexpr float kTouching = 1e-4f;     // depth inside another solid that still counts as touching
constexpr int kCheckedAngles = 9;      // articulation angles at which no kept point may be hidden

std::string where(const ObjectDefinition& d) { return "object '" + d.name + "'"; }

void check_rotation(const Mat3f& R, const std::string& what) {
  const Mat3f RtR = R.transposed() * R;
  float err = 0;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) err = std::max(err, std::abs(RtR.m[i][j] - (i == j ? 1.f : 0.f)));
  const Vec3f c0{R.m[0][0], R.m[1][0], R.m[2][0]}, c1{R.m[0][1], R.m[1][1], R.m[2][1]},
      c2{R.m[0][2], R.m[1][2], R.m[2][2]};
  check(err < 1e-4f && geometry::dot(geometry::cross(c0, c1), c2) > 0,
        what + ": rest_rotation is not a rotation (orthonormal, det +1); build it with rotation_about");
}

void check_definition(const ObjectDefinition& d) {
  check(!d.name.empty(), "hoi::objects::Object: the definition has no name; give every object one");
  const std::string w = where(d);
  const bool art = d.category == Category::articulated;
  const std::vector<std::string> expected =
      art ? std::vector<std::string>{"bottom", "top"} : std::vector<std::string>{"bottom"};
  check(d.parts.size() == expected.size(), w + ": has " + std::to_string(d.parts.size()) + " parts; a " +
                                               to_string(d.category) + " object has " +
                                               (art ? "two, \"bottom\" and \"top\"" : "one, \"bottom\""));
  for (size_t i = 0; i < d.parts.size(); ++i) {
    const Part& p = d.parts[i];
    check(p.name == expected[i],
          w + ": part " + std::to_string(i) + " is called '" + p.name + "'; it must be '" + expected[i] + "'");
    geometry::validate(p.mesh, w + " part '" + p.name + "' mesh");
    check(!p.mesh.faces.empty(), w + ": part '" + p.name + "' has an empty mesh; give it triangles");
  }
  const auto [lo, hi] = d.articulation_range;
  if (art)
    check(std::isfinite(lo) && std::isfinite(hi) && lo < hi, w + ": articulation range [" + std::to_string(lo) + ", " +
                                                                 std::to_string(hi) +
                                                                 "] must be finite with min < max (radians)");
  else
    check(lo == 0 && hi == 0, w + ": a rigid object's articulation range must be [0, 0]");
  check_rotation(d.rest_rotation, w);
}

// A dense area-weighted sample of all parts, with the part (and, for solids, the solid) whose
// facet each sample lies on.
struct DenseSample {
  geometry::SurfaceSamples surface;
  std::vector<int64_t> part, solid;
};

DenseSample dense_sample(const ObjectDefinition& d) {
  std::vector<TriMesh> meshes;
  std::vector<size_t> face_end;  // cumulative face counts: the part of a face
  for (const auto& p : d.parts) {
    meshes.push_back(p.mesh);
    face_end.push_back((face_end.empty() ? 0 : face_end.back()) + p.mesh.faces.size());
  }
  uint64_t seed = 1469598103934665603ull;  // FNV-1a of the name: reproducible, differs per object
  for (unsigned char c : d.name) seed = (seed ^ c) * 1099511628211ull;
  DenseSample s{geometry::sample_surface(geometry::merged(meshes), kDenseSamples, seed), {}, {}};
  const size_t n = s.surface.points.size();
  s.part.resize(n);
  s.solid.assign(n, 0);
  for (size_t i = 0; i < n; ++i)
    s.part[i] =
        std::upper_bound(face_end.begin(), face_end.end(), static_cast<size_t>(s.surface.face[i])) - face_end.begin();
  for (size_t k = 0; k < d.parts.size(); ++k) {
    std::vector<size_t> solid_end;
    for (const auto& solid : d.parts[k].solids)
      solid_end.push_back((solid_end.empty() ? 0 : solid_end.back()) + solid_mesh(solid).faces.size());
    if (solid_end.empty()) continue;
    check(solid_end.back() == d.parts[k].mesh.faces.size(), where(d) + ": part '" + d.parts[k].name +
                                                                "' has a mesh that is not its merged solid meshes; "
                                                                "build the part with make_part()");
    const size_t begin = k ? face_end[k - 1] : 0;
    for (size_t i = 0; i < n; ++i)
      if (s.part[i] == static_cast<int64_t>(k))
        s.solid[i] =
            std::upper_bound(solid_end.begin(), solid_end.end(), s.surface.face[i] - begin) - solid_end.begin();
  }
  return s;
}

// Which samples lie on the outer surface: on their solid's exact surface, not inside another
// solid of the part nor on a face where two of them touch, and outside the other part at every
// angle of the articulation range. Samples of scanned parts are taken as they are. [n] bool.
at::Tensor outer_surface(const ObjectDefinition& d, const DenseSample& s) {
  at::NoGradGuard no_grad;
  const auto n = static_cast<int64_t>(s.part.size());
  const auto xyz = at::from_blob(const_cast<Vec3f*>(s.surface.points.data()), {n, 3}, at::kFloat);  // [n,3]
  const auto out = xyz + at::from_blob(const_cast<Vec3f*>(s.surface.normals.data()), {n, 3}, at::kFloat) * kOnSurface;
  const auto own = at::from_blob(const_cast<int64_t*>(s.part.data()), {n}, at::kLong);            // [n]
  const auto own_solid = at::from_blob(const_cast<int64_t*>(s.solid.data()), {1, n}, at::kLong);  // [1,n]
  const auto on_top = own.eq(1).unsqueeze(1);                                                     // [n,1]
  auto keep = at::ones({n}, at::kBool);
  for (size_t k = 0; k < d.parts.size(); ++k) {
    const auto& solids = d.parts[k].solids;
    if (solids.empty()) continue;
    const auto mine = own.eq(static_cast<int64_t>(k));
    std::vector<at::Tensor> each;
    for (const auto& solid : solids) each.push_back(solid_sdf(solid, xyz));
    const auto D = at::stack(each);                                                         // [S,n]
    const auto idx = at::where(mine.unsqueeze(0), own_solid, at::zeros_like(own_solid));    // [1,n]
    const auto self = D.gather(0, idx).squeeze(0);                                          // [n]
    const auto others = D.scatter(0, idx, std::numeric_limits<float>::infinity()).amin(0);  // [n]
    keep &= ~mine | ((self.abs() < kOnSurface) & (others > -kTouching) & (union_sdf(solids, out) > 0));
    if (d.parts.size() == 1) continue;
    const auto [lo, hi] = d.articulation_range;
    for (int a = 0; a < kCheckedAngles; ++a) {
      const auto A = articulation_rotation(at::full({1}, lo + (hi - lo) * a / (kCheckedAngles - 1)))[0];  // [3,3]
      const auto posed = at::where(on_top, at::matmul(xyz, A.t()), xyz);  // canonical at this angle
      const auto in_part = k == 1 ? at::matmul(posed, A) : posed;         // part k's own frame
      keep &= mine | (union_sdf(solids, in_part) > -kOnSurface);
    }
  }
  return keep;
}

// Moves points of analytic parts from their facets onto the exact surface (one Newton step along
// the gradient of their solid's distance) and takes the gradient as the normal where it is well
// defined: unit length and agreeing with the facet, so not on edges and corners.
void project_onto_solids(const ObjectDefinition& d, const std::vector<int64_t>& solid, at::Tensor& points,
                         at::Tensor& normals, const at::Tensor& labels) {
  torch::AutoGradMode grad_on(true);  // objects may be built first inside a caller's NoGradGuard
  for (size_t k = 0; k < d.parts.size(); ++k) {
    const auto& solids = d.parts[k].solids;
    const auto rows = at::nonzero(labels.eq(static_cast<int64_t>(k))).squeeze(1);  // [m]
    if (solids.empty() || rows.numel() == 0) continue;
    const auto idx =
        at::from_blob(const_cast<int64_t*>(solid.data()), {labels.size(0)}, at::kLong).index_select(0, rows);
    const auto p = points.index_select(0, rows).requires_grad_(true);  // [m,3]
    std::vector<at::Tensor> each;
    for (const auto& s : solids) each.push_back(solid_sdf(s, p));
    const auto dist = at::stack(each).gather(0, idx.unsqueeze(0)).squeeze(0);  // [m]
    const auto g = torch::autograd::grad({dist.sum()}, {p})[0];                // [m,3]
    at::NoGradGuard no_grad;
    const auto len = g.norm(2, 1, true);  // [m,1]
    const auto facet = normals.index_select(0, rows);
    const auto unit = g / len.clamp_min(1e-12);
    const auto smooth = (len - 1).abs().lt(1e-3) & (unit * facet).sum(1, true).gt(0.7);  // [m,1]
    points.index_copy_(0, rows, p.detach() - dist.detach().unsqueeze(1) * unit * smooth);
    normals.index_copy_(0, rows, at::where(smooth, unit, facet));
  }
}

// kNumPoints surface points: the outer-surface samples, farthest-point sampled, then projected
// onto the exact surface. Fills points [P,3], normals [P,3] and part labels [P].
void sample_points(const ObjectDefinition& d, at::Tensor& points, at::Tensor& normals, at::Tensor& labels) {
  const DenseSample s = dense_sample(d);
  const auto kept = at::nonzero(outer_surface(d, s)).squeeze(1);  // [m]
  check(kept.size(0) >= Object::kNumPoints,
        where(d) + ": only " + std::to_string(kept.size(0)) + " of " + std::to_string(s.part.size()) +
            " surface samples lie on the outer surface; its solids overlap too much or their meshes do "
            "not match their signed distances");
  const auto kept_a = kept.accessor<int64_t, 1>();
  std::vector<Vec3f> candidates;
  candidates.reserve(kept.size(0));
  for (int64_t i = 0; i < kept.size(0); ++i) candidates.push_back(s.surface.points[kept_a[i]]);
  const auto fps = geometry::farthest_point_sampling(candidates, Object::kNumPoints, 0);

  points = at::empty({Object::kNumPoints, 3}, at::kFloat);  // [P,3]
  normals = at::empty({Object::kNumPoints, 3}, at::kFloat);
  labels = at::empty({Object::kNumPoints}, at::kLong);
  std::vector<int64_t> solid(Object::kNumPoints);
  auto pa = points.accessor<float, 2>();
  auto na = normals.accessor<float, 2>();
  auto la = labels.accessor<int64_t, 1>();
  for (int i = 0; i < Object::kNumPoints; ++i) {
    const int64_t src = kept_a[fps[i]];
    for (int c = 0; c < 3; ++c) {
      pa[i][c] = s.surface.points[src][c];
      na[i][c] = s.surface.normals[src][c];
    }
    la[i] = s.part[src];
    solid[i] = s.solid[src];
  }
  project_onto_solids(d, solid, points, normals, labels);
}

void check_pose(const torch::Tensor& angle, const torch::Tensor& R, const torch::Tensor& t, const std::string& fn) {
  check(R.defined() && R.dim() == 3 && R.size(1) == 3 && R.size(2) == 3,
        "hoi::objects::Object::" + fn + ": R must be [B, 3, 3]");
  const int64_t B = R.size(0);
  check(t.defined() && t.dim() == 2 && t.size(0) == B && t.size(1) == 3,
        "hoi::objects::Object::" + fn + ": t must be [B, 3] with B = " + std::to_string(B) + " as R");
  check(angle.defined() && angle.dim() == 1 && angle.size(0) == B,
        "hoi::objects::Object::" + fn + ": angle must be [B] with B = " + std::to_string(B) +
            " as R (zeros for rigid objects)");
}

}  // namespace

Part make_part(std::string name, std::vector<Solid> solids) {
  std::vector<TriMesh> meshes;
  for (const auto& s : solids) meshes.push_back(solid_mesh(s));
  return {std::move(name), geometry::merged(meshes), std::move(solids)};
}

const char* to_string(Category category) { return category == Category::articulated ? "articulated" : "rigid"; }

GridSource build_grids(int resolution, float padding) {
  return [resolution, padding](const ObjectDefinition& d) {
    std::vector<geometry::SdfGrid> grids;
    for (const auto& p : d.parts)
      if (p.solids.empty()) grids.push_back(geometry::SdfGrid::from_mesh(p.mesh, resolution, padding));
    return grids;
  };
}

torch::Tensor articulation_rotation(const torch::Tensor& angle) {
  const auto c = angle.cos(), s = angle.sin();
  const auto zero = at::zeros_like(angle), one = at::ones_like(angle);
  auto shape = angle.sizes().vec();
  shape.push_back(3);
  shape.push_back(3);
  return at::stack({c, s, zero, -s, c, zero, zero, zero, one}, -1).view(shape);  // [..., 3, 3]
}

Mat3f articulation_rotation(float angle) { return geometry::rotation_about(geometry::Vec3f{0, 0, -1}, angle); }

// The grids of the mesh parts, and their tensors on each device and dtype they were asked for.
struct Object::Grids {
  std::vector<std::optional<geometry::SdfGrid>> part;  // per part; empty for analytic parts
  std::mutex mutex;
  std::map<std::string, std::vector<torch::Tensor>> tensors;  // "device/dtype" -> per part

  torch::Tensor tensor(int k, const torch::Tensor& like) {
    const std::string key = like.device().str() + "/" + std::string(c10::toString(like.scalar_type()));
    std::lock_guard<std::mutex> lock(mutex);
    auto& per_part = tensors[key];
    if (per_part.empty()) {
      for (const auto& g : part)
        per_part.push_back(g ? g->tensor().to(like.device(), like.scalar_type()) : torch::Tensor());
    }
    return per_part[k];
  }
};

Object::Object(ObjectDefinition definition, GridSource grids)
    : def_(std::move(definition)), grid_source_(std::move(grids)) {
  check_definition(def_);
  for (const auto& p : def_.parts) {
    prepared_solids_.emplace_back();
    for (const auto& solid : p.solids) prepared_solids_.back().push_back(prepare_solid(solid));
  }
  std::vector<Vec3f> all, rest;
  for (const auto& p : def_.parts) all.insert(all.end(), p.mesh.vertices.begin(), p.mesh.vertices.end());
  canonical_bounds_ = geometry::bounds(all);
  rest.reserve(all.size());
  for (const auto& v : all) rest.push_back(def_.rest_rotation * v);
  const Aabb rest_box = geometry::bounds(rest);
  rest_size_ = rest_box.size();
  rest_height_ = -rest_box.lo.z;
  sample_points(def_, points_, normals_, point_parts_);
  top_mask_ = point_parts_.eq(1).unsqueeze(1);  // [P,1]
}

int Object::part_index(const std::string& name) const {
  std::string names;
  for (size_t i = 0; i < def_.parts.size(); ++i) {
    if (def_.parts[i].name == name) return static_cast<int>(i);
    names += (i ? ", " : "") + def_.parts[i].name;
  }
  throw Error(where(def_) + " has no part '" + name + "'; its parts are: " + names);
}

bool Object::analytic() const {
  for (const auto& p : def_.parts)
    if (p.solids.empty()) return false;
  return true;
}

std::vector<TriMesh> Object::posed_meshes(float angle, const Mat3f& R, const Vec3f& t) const {
  std::vector<TriMesh> out;
  for (size_t k = 0; k < def_.parts.size(); ++k) {
    const TriMesh& m = def_.parts[k].mesh;
    out.push_back(k == 1 ? geometry::transformed(geometry::transformed(m, articulation_rotation(angle), {}), R, t)
                         : geometry::transformed(m, R, t));
  }
  return out;
}

std::vector<TriMesh> Object::rest_meshes(float angle) const {
  return posed_meshes(angle, def_.rest_rotation, {0, 0, rest_height_});
}

PosedPoints Object::posed_points(const torch::Tensor& angle, const torch::Tensor& R, const torch::Tensor& t) const {
  check_pose(angle, R, t, "posed_points");
  const auto opts = R.options();
  const int64_t B = R.size(0);
  auto p = points_.to(opts).unsqueeze(0).expand({B, -1, -1});   // [B,P,3]
  auto n = normals_.to(opts).unsqueeze(0).expand({B, -1, -1});  // [B,P,3]
  if (articulated()) {
    const auto A = articulation_rotation(angle.to(opts)).transpose(1, 2);  // [B,3,3], rows: p A^T
    const auto mask = top_mask_.to(R.device());                            // [P,1]
    p = at::where(mask, at::matmul(p, A), p);
    n = at::where(mask, at::matmul(n, A), n);
  }
  const auto Rt = R.transpose(1, 2);  // [B,3,3]
  return {at::matmul(p, Rt) + t.unsqueeze(1), at::matmul(n, Rt)};
}

torch::Tensor Object::sdf(const torch::Tensor& points, const torch::Tensor& angle, const torch::Tensor& R,
                          const torch::Tensor& t) const {
  check_pose(angle, R, t, "sdf");
  check(points.defined() && points.dim() == 3 && points.size(0) == R.size(0) && points.size(2) == 3,
        "hoi::objects::Object::sdf: points must be [B, N, 3] with B = " + std::to_string(R.size(0)) + " as R");
  const auto local = at::matmul(points - t.unsqueeze(1), R);  // [B,N,3]: R^T (p - t) as rows
  return sdf_canonical(local, angle);
}

namespace {
// The plain float paths (the *_values queries) read CPU float32 tensors only.
void check_cpu_float(std::initializer_list<const torch::Tensor*> tensors, const char* what) {
  for (const auto* x : tensors)
    check(x->device().is_cpu() && x->scalar_type() == at::kFloat,
          std::string("hoi::objects::Object::") + what + ": takes CPU float32 tensors; use sdf() or posed_points() " +
              "for other devices and dtypes");
}
}  // namespace

// The signed distance of world points under frame poses read from the pose tensors' floats.
struct Object::PosedQuery {
  const Object& object;
  const float *a, *r, *t;
  Grids* grids;
  float cap = std::numeric_limits<float>::infinity();  // distances at or above it come back as cap
  float distance(int64_t b, const float* q) const {
    Mat3f Rt;  // R^T: world -> canonical
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) Rt.m[i][j] = r[b * 9 + j * 3 + i];
    const Vec3f local = Rt * (Vec3f{q[0], q[1], q[2]} - Vec3f{t[b * 3], t[b * 3 + 1], t[b * 3 + 2]});
    float d = part(0, local);
    if (object.articulated()) {
      // Into the top's frame: A^T with A = articulation_rotation(angle), as sdf_canonical's rows.
      const float c = std::cos(a[b]), s = std::sin(a[b]);
      d = std::min(d, part(1, Vec3f{c * local.x - s * local.y, s * local.x + c * local.y, local.z}));
    }
    return d;
  }
  float part(size_t k, const Vec3f& q) const {
    const Part& pt = object.def_.parts[k];
    return pt.solids.empty() ? std::min(grids->part[k]->query(q), cap)
                             : union_sdf_below(pt.solids, object.prepared_solids_[k], q, cap);
  }
};

torch::Tensor Object::sdf_values(const torch::Tensor& points, const torch::Tensor& angle, const torch::Tensor& R,
                                 const torch::Tensor& t, float cap) const {
  check_pose(angle, R, t, "sdf_values");
  check(points.defined() && points.dim() == 3 && points.size(0) == R.size(0) && points.size(2) == 3,
        "hoi::objects::Object::sdf_values: points must be [B, N, 3] with B = " + std::to_string(R.size(0)) + " as R");
  check_cpu_float({&points, &angle, &R, &t}, "sdf_values");
  const auto P = points.contiguous(), A = angle.contiguous(), Rc = R.contiguous(), T = t.contiguous();
  const int64_t B = P.size(0), N = P.size(1);
  auto out = at::empty({B, N}, P.options());
  const PosedQuery query{
      *this, A.data_ptr<float>(), Rc.data_ptr<float>(), T.data_ptr<float>(), analytic() ? nullptr : &grids(), cap};
  const float* p = P.data_ptr<float>();
  float* o = out.data_ptr<float>();
  for (int64_t b = 0; b < B; ++b)
    for (int64_t n = 0; n < N; ++n) o[b * N + n] = query.distance(b, p + (b * N + n) * 3);
  return out;
}

torch::Tensor Object::sdf_values_at(const torch::Tensor& points, const torch::Tensor& pose, const torch::Tensor& angle,
                                    const torch::Tensor& R, const torch::Tensor& t, float cap) const {
  check_pose(angle, R, t, "sdf_values_at");
  check(points.defined() && points.dim() == 2 && points.size(1) == 3 && pose.defined() && pose.dim() == 1 &&
            pose.size(0) == points.size(0) && pose.scalar_type() == at::kLong,
        "hoi::objects::Object::sdf_values_at: points must be [M, 3] and pose [M] int64");
  check_cpu_float({&points, &angle, &R, &t}, "sdf_values_at");
  const auto P = points.contiguous(), F = pose.contiguous(), A = angle.contiguous(), Rc = R.contiguous(),
             T = t.contiguous();
  const int64_t M = P.size(0), B = R.size(0);
  auto out = at::empty({M}, P.options());
  const PosedQuery query{
      *this, A.data_ptr<float>(), Rc.data_ptr<float>(), T.data_ptr<float>(), analytic() ? nullptr : &grids(), cap};
  const float* p = P.data_ptr<float>();
  const int64_t* f = F.data_ptr<int64_t>();
  float* o = out.data_ptr<float>();
  for (int64_t m = 0; m < M; ++m) {
    if (f[m] < 0 || f[m] >= B)
      throw Error("hoi::objects::Object::sdf_values_at: pose index " + std::to_string(f[m]) + " outside the " +
                  std::to_string(B) + " poses");
    o[m] = query.distance(f[m], p + m * 3);
  }
  return out;
}

torch::Tensor Object::posed_points_values(const torch::Tensor& index, const torch::Tensor& angle,
                                          const torch::Tensor& R, const torch::Tensor& t) const {
  check_pose(angle, R, t, "posed_points_values");
  check_cpu_float({&angle, &R, &t}, "posed_points_values");
  const int64_t P = points_.size(0);
  check(index.defined() && index.dim() == 1 && index.scalar_type() == at::kLong &&
            (index.numel() == 0 || (index.min().item<int64_t>() >= 0 && index.max().item<int64_t>() < P)),
        "hoi::objects::Object::posed_points_values: index must be [I] int64 into the " + std::to_string(P) +
            " surface points");
  const auto I = index.contiguous(), A = angle.contiguous(), Rc = R.contiguous(), T = t.contiguous();
  const auto pts = points_.to(at::kFloat).contiguous();
  const auto top = top_mask_.contiguous();
  const int64_t B = R.size(0), n = I.size(0);
  auto out = at::empty({B, n, 3}, pts.options());
  const float *p = pts.data_ptr<float>(), *a = A.data_ptr<float>(), *r = Rc.data_ptr<float>(),
              *tt = T.data_ptr<float>();
  const bool* on_top = top.data_ptr<bool>();
  const int64_t* ix = I.data_ptr<int64_t>();
  float* o = out.data_ptr<float>();
  for (int64_t b = 0; b < B; ++b) {
    const float c = std::cos(a[b]), s = std::sin(a[b]);
    const float* rb = r + b * 9;
    for (int64_t k = 0; k < n; ++k) {
      const float* q = p + ix[k] * 3;
      float x = q[0], y = q[1], z = q[2];
      if (articulated() && on_top[ix[k]]) {  // p A^T, A = articulation_rotation(angle)
        const float x2 = c * x + s * y, y2 = -s * x + c * y;
        x = x2, y = y2;
      }
      float* ok = o + (b * n + k) * 3;
      for (int i = 0; i < 3; ++i) ok[i] = rb[i * 3] * x + rb[i * 3 + 1] * y + rb[i * 3 + 2] * z + tt[b * 3 + i];
    }
  }
  return out;
}

torch::Tensor Object::sdf_canonical(const torch::Tensor& points, const torch::Tensor& angle) const {
  check(points.defined() && points.dim() == 3 && points.size(2) == 3,
        "hoi::objects::Object::sdf_canonical: points must be [B, N, 3]");
  check(angle.defined() && angle.dim() == 1 && angle.size(0) == points.size(0),
        "hoi::objects::Object::sdf_canonical: angle must be [B] with B = " + std::to_string(points.size(0)) +
            " as the points");
  auto d = part_sdf(0, points);  // [B,N]
  if (articulated()) {
    const auto A = articulation_rotation(angle.to(points.options()));  // [B,3,3]
    d = at::minimum(d, part_sdf(1, at::matmul(points, A)));            // A^T p as rows
  }
  return d;
}

torch::Tensor Object::part_sdf(int part, const torch::Tensor& points) const {
  check(part >= 0 && part < static_cast<int>(def_.parts.size()), where(def_) + ": part index " + std::to_string(part) +
                                                                     " is out of range (it has " +
                                                                     std::to_string(def_.parts.size()) + " parts)");
  const Part& p = def_.parts[part];
  if (!p.solids.empty()) return union_sdf(p.solids, points);
  Grids& g = grids();
  return g.part[part]->query(points, g.tensor(part, points));
}

void Object::prepare_sdf() const { grids(); }

Object::Grids& Object::grids() const {
  std::call_once(grids_once_, [this] {
    auto g = std::make_shared<Grids>();
    g->part.resize(def_.parts.size());
    if (!analytic()) {
      check(static_cast<bool>(grid_source_),
            where(def_) + ": has mesh parts but no grid source; construct it with build_grids()");
      auto built = grid_source_(def_);
      size_t next = 0;
      for (size_t k = 0; k < def_.parts.size(); ++k) {
        if (!def_.parts[k].solids.empty()) continue;
        check(next < built.size(), where(def_) + ": the grid source returned " + std::to_string(built.size()) +
                                       " grids, fewer than its mesh parts");
        g->part[k] = std::move(built[next++]);
      }
    }
    grids_ = std::move(g);
  });
  return *grids_;
}

}  // namespace hoi::objects

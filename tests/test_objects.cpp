// Checks the object library against what the grasp and contact losses rely on: parts, surface
// samples on the surface, signed-distance signs (winding numbers as the oracle), sizes a person
// expects, ARCTIC articulation, gradients, names and the disk cache of the grids.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <unistd.h>
#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <limits>
#include <map>
#include <random>
#include <set>

#include "hoi/core/error.h"
#include "hoi/geometry/rotation.h"
#include "hoi/geometry/sdf.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/library.h"

namespace ho = hoi::objects;
namespace hg = hoi::geometry;

namespace {

// The library every test shares: default options, so scanned grids come from the asset cache.
const ho::ObjectLibrary& library() {
  static const ho::ObjectLibrary lib;
  return lib;
}

torch::Tensor to_tensor(const std::vector<hg::Vec3f>& v) {  // [N,3]
  return torch::from_blob(const_cast<hg::Vec3f*>(v.data()), {static_cast<int64_t>(v.size()), 3}, torch::kFloat32)
      .clone();
}

std::vector<hg::Vec3f> to_points(const torch::Tensor& t) {  // [N,3] -> points
  auto c = t.to(torch::kFloat32).contiguous();
  std::vector<hg::Vec3f> out(c.size(0));
  std::memcpy(out.data(), c.data_ptr<float>(), sizeof(float) * 3 * out.size());
  return out;
}

// Signed distance of canonical points at angle 0, [N,3] -> [N].
torch::Tensor sdf0(const ho::Object& o, const torch::Tensor& p) {
  return o.sdf_canonical(p.unsqueeze(0), torch::zeros({1}, p.options())).squeeze(0);
}

hg::TriMesh whole_mesh(const ho::Object& o) { return hg::merged(o.rest_meshes(0)); }

// The canonical meshes of all parts at angle 0.
hg::TriMesh canonical_mesh(const ho::Object& o) {
  std::vector<hg::TriMesh> m;
  for (const auto& p : o.parts()) m.push_back(p.mesh);
  return hg::merged(m);
}

// Distance from p to triangle (a, b, c), by the closest point's Voronoi region (Ericson, Real-Time
// Collision Detection, 5.1.5): the test's own oracle, brute force over a mesh.
float triangle_distance(const hg::Vec3f& p, const hg::Vec3f& a, const hg::Vec3f& b, const hg::Vec3f& c) {
  const hg::Vec3f ab = b - a, ac = c - a, ap = p - a;
  const float d1 = hg::dot(ab, ap), d2 = hg::dot(ac, ap);
  if (d1 <= 0 && d2 <= 0) return hg::norm(ap);
  const hg::Vec3f bp = p - b;
  const float d3 = hg::dot(ab, bp), d4 = hg::dot(ac, bp);
  if (d3 >= 0 && d4 <= d3) return hg::norm(bp);
  const float vc = d1 * d4 - d3 * d2;
  if (vc <= 0 && d1 >= 0 && d3 <= 0) return hg::norm(p - (a + ab * (d1 / (d1 - d3))));
  const hg::Vec3f cp = p - c;
  const float d5 = hg::dot(ab, cp), d6 = hg::dot(ac, cp);
  if (d6 >= 0 && d5 <= d6) return hg::norm(cp);
  const float vb = d5 * d2 - d1 * d6;
  if (vb <= 0 && d2 >= 0 && d6 <= 0) return hg::norm(p - (a + ac * (d2 / (d2 - d6))));
  const float va = d3 * d6 - d5 * d4;
  if (va <= 0 && d4 - d3 >= 0 && d5 - d6 >= 0)
    return hg::norm(p - (b + (c - b) * ((d4 - d3) / ((d4 - d3) + (d5 - d6)))));
  const float denom = va + vb + vc;
  if (denom <= 0) return std::min({hg::norm(ap), hg::norm(bp), hg::norm(cp)});  // degenerate sliver
  return hg::norm(p - (a + ab * (vb / denom) + ac * (vc / denom)));
}

float mesh_distance(const hg::TriMesh& m, const hg::Vec3f& p) {
  float best = std::numeric_limits<float>::infinity();
  for (const auto& f : m.faces)
    best = std::min(best, triangle_distance(p, m.vertices[f[0]], m.vertices[f[1]], m.vertices[f[2]]));
  return best;
}

// Grid objects are accurate to about a grid spacing; analytic ones put their points on the exact
// surface (points on edges stay on their facets, within the 0.1 mm chord error).
float surface_tolerance(const ho::Object& o) { return o.analytic() ? 2e-4f : 3e-3f; }

}  // namespace

TEST(ObjectLibrary, HasTheCatalogueWithPartsAndSamples) {
  const auto& lib = library();
  ASSERT_GE(lib.names().size(), 17u);
  int rigid = 0, articulated = 0;
  for (const auto& name : lib.names()) {
    SCOPED_TRACE(name);
    auto o = lib.get(name);
    EXPECT_EQ(o->name(), name);
    EXPECT_FALSE(o->description().empty());
    if (o->articulated()) {
      ++articulated;
      ASSERT_EQ(o->parts().size(), 2u);
      EXPECT_EQ(o->parts()[0].name, "bottom");
      EXPECT_EQ(o->parts()[1].name, "top");
      EXPECT_EQ(o->part_index("top"), 1);
      EXPECT_LT(o->articulation_range()[0], o->articulation_range()[1]);
    } else {
      ++rigid;
      ASSERT_EQ(o->parts().size(), 1u);
      EXPECT_EQ(o->parts()[0].name, "bottom");
      EXPECT_EQ(o->articulation_range()[1], 0.f);
    }
    EXPECT_THROW(o->part_index("lid"), hoi::Error);
    ASSERT_EQ(o->points().sizes(), (std::vector<int64_t>{1024, 3}));
    ASSERT_EQ(o->normals().sizes(), (std::vector<int64_t>{1024, 3}));
    ASSERT_EQ(o->point_parts().sizes(), (std::vector<int64_t>{1024}));
    EXPECT_LT((o->normals().norm(2, 1) - 1).abs().max().item<float>(), 1e-4f);
    for (size_t k = 0; k < o->parts().size(); ++k)  // each part keeps a share of the points
      EXPECT_GE(o->point_parts().eq(static_cast<int64_t>(k)).sum().item<int64_t>(), 32) << "part " << k;
    // Farthest-point sampling spreads the points: no two coincide.
    auto d = torch::cdist(o->points(), o->points()) + torch::eye(1024) * 1e3;
    EXPECT_GT(d.min().item<float>(), 1e-4f);
  }
  EXPECT_GE(rigid, 12);
  EXPECT_GE(articulated, 5);
}

TEST(ObjectLibrary, UnknownNameListsTheKnownOnes) {
  try {
    library().get("spoon");
    FAIL() << "expected hoi::Error";
  } catch (const hoi::Error& e) {
    const std::string msg = e.what();
    EXPECT_NE(msg.find("unknown object 'spoon'"), std::string::npos) << msg;
    for (const char* n : {"mug", "stanfordbunny", "laptop", "scissors"})
      EXPECT_NE(msg.find(n), std::string::npos) << msg;
  }
  EXPECT_FALSE(library().contains("spoon"));
  EXPECT_TRUE(library().contains("teapot"));
}

TEST(ObjectLibrary, SizesArePlausible) {
  // name -> {height range at rest (world z), longest rest extent range}, metres.
  const std::map<std::string, std::array<float, 4>> rigid = {
      {"mug", {0.08f, 0.13f, 0.09f, 0.13f}},         {"cup", {0.07f, 0.13f, 0.07f, 0.13f}},
      {"bowl", {0.04f, 0.10f, 0.12f, 0.20f}},        {"wineglass", {0.15f, 0.25f, 0.15f, 0.25f}},
      {"waterbottle", {0.18f, 0.30f, 0.18f, 0.30f}}, {"apple", {0.06f, 0.10f, 0.06f, 0.10f}},
      {"banana", {0.02f, 0.05f, 0.14f, 0.25f}},      {"cube", {0.04f, 0.08f, 0.04f, 0.08f}},
      {"sphere", {0.05f, 0.09f, 0.05f, 0.09f}},      {"cylinder", {0.08f, 0.15f, 0.08f, 0.15f}},
      {"torus", {0.02f, 0.05f, 0.08f, 0.16f}},       {"hammer", {0.02f, 0.05f, 0.25f, 0.40f}},
      {"knife", {0.01f, 0.03f, 0.18f, 0.35f}},       {"flashlight", {0.12f, 0.30f, 0.12f, 0.30f}},
      {"toothbrush", {0.01f, 0.03f, 0.15f, 0.22f}},  {"fryingpan", {0.03f, 0.08f, 0.25f, 0.45f}},
      {"lightbulb", {0.08f, 0.14f, 0.08f, 0.14f}},   {"stanfordbunny", {0.10f, 0.20f, 0.10f, 0.20f}},
      {"teapot", {0.07f, 0.15f, 0.15f, 0.25f}}};
  // ARCTIC's canonical extents (x, y, z) from hoi-facts.md; x and z within 20 %, y (the
  // thickness of flat objects) within the range given.
  const std::map<std::string, std::array<float, 4>> arctic = {
      {"box", {0.26f, 0.20f, 0.30f, 0.34f}},        {"laptop", {0.20f, 0.015f, 0.07f, 0.33f}},
      {"notebook", {0.16f, 0.02f, 0.06f, 0.24f}},   {"phone", {0.11f, 0.015f, 0.04f, 0.06f}},
      {"microwave", {0.24f, 0.24f, 0.32f, 0.14f}},  {"ketchup", {0.21f, 0.06f, 0.10f, 0.08f}},
      {"waffleiron", {0.20f, 0.04f, 0.08f, 0.17f}}, {"scissors", {0.17f, 0.05f, 0.09f, 0.014f}}};
  for (const auto& name : library().names()) {
    SCOPED_TRACE(name);
    auto o = library().get(name);
    const hg::Vec3f s = o->rest_size();
    if (o->articulated()) {
      ASSERT_TRUE(arctic.count(name)) << "add the expected size of " << name << " to this test";
      const auto& e = arctic.at(name);
      const hg::Vec3f c = o->canonical_bounds().size();
      EXPECT_NEAR(c.x, e[0], 0.2f * e[0]);
      EXPECT_GE(c.y, e[1]);
      EXPECT_LE(c.y, e[2]);
      EXPECT_NEAR(c.z, e[3], 0.2f * e[3]);
    } else {
      ASSERT_TRUE(rigid.count(name)) << "add the expected size of " << name << " to this test";
      const auto& e = rigid.at(name);
      EXPECT_GE(s.z, e[0]);
      EXPECT_LE(s.z, e[1]);
      const float longest = std::max({s.x, s.y, s.z});
      EXPECT_GE(longest, e[2]);
      EXPECT_LE(longest, e[3]);
    }
  }
  // The mug's handle sticks out: wider than its 8.2 cm body.
  const hg::Vec3f mug = library().get("mug")->rest_size();
  EXPECT_GT(std::max(mug.x, mug.y), 0.1f);
}

TEST(ObjectLibrary, RestPoseStandsOnTheTable) {
  for (const auto& name : library().names()) {
    SCOPED_TRACE(name);
    auto o = library().get(name);
    const auto box = hg::bounds(whole_mesh(*o).vertices);
    EXPECT_NEAR(box.lo.z, 0.f, 1e-5f);
    EXPECT_NEAR(box.size().z, o->rest_size().z, 1e-5f);
    EXPECT_GT(o->rest_height(), 0.f);
  }
  // Flat articulated objects lie on their bottom part, lid up: the top is above the bottom.
  auto laptop = library().get("laptop");
  const auto meshes = laptop->rest_meshes(0);
  EXPECT_GE(hg::bounds(meshes[1].vertices).lo.z, hg::bounds(meshes[0].vertices).hi.z - 1e-5f);
}

TEST(ObjectLibrary, SurfacePointsLieOnTheSurface) {
  for (const auto& name : library().names()) {
    SCOPED_TRACE(name);
    auto o = library().get(name);
    auto d = sdf0(*o, o->points());  // [1024]
    EXPECT_LT(d.abs().max().item<float>(), surface_tolerance(*o));
    EXPECT_LT(d.abs().mean().item<float>(), surface_tolerance(*o) / 3);
    // The normals point out of their part, as the contact losses assume: a little way along
    // them is outside it (all but points in concave corners).
    const float step = o->analytic() ? 1e-3f : 4e-3f;
    for (size_t k = 0; k < o->parts().size(); ++k) {
      auto mine = o->point_parts().eq(static_cast<int64_t>(k));
      auto out = o->part_sdf(static_cast<int>(k), (o->points() + o->normals() * step).index({mine}));
      EXPECT_GT(out.gt(0).to(torch::kFloat32).mean().item<float>(), 0.97f) << "part " << k;
    }
  }
}

// Winding numbers of the parts' meshes are the inside oracle: every object's signed distance must
// be negative where the winding number is about 1, positive where it is about 0, and, outside an
// analytic object, equal to the distance to its mesh.
TEST(ObjectLibrary, SignAgreesWithWindingNumbers) {
  std::mt19937 rng(7);
  for (const auto& name : library().names()) {
    SCOPED_TRACE(name);
    auto o = library().get(name);
    const hg::TriMesh mesh = canonical_mesh(*o);
    const float margin = o->analytic() ? 1e-3f : 4e-3f;  // skip points this close to the surface

    // Interior points of every part: surface points moved inwards, kept where the winding number
    // says they are inside.
    for (size_t k = 0; k < o->parts().size(); ++k) {
      auto mine = torch::nonzero(o->point_parts().eq(static_cast<int64_t>(k))).squeeze(1).slice(0, 0, 1024, 2);
      auto inward = o->points().index({mine}) - o->normals().index({mine}) * (o->analytic() ? 5e-4f : 5e-3f);
      const auto pts = to_points(inward);
      const auto wn = hg::winding_numbers(o->parts()[k].mesh, pts);
      // Facets of curved solids lie up to 0.2 mm off the exact surface: keep clear of them.
      const float clearance = o->analytic() ? 3e-4f : margin;
      std::vector<hg::Vec3f> inside;
      for (size_t i = 0; i < pts.size(); ++i)
        if (wn[i] > 0.9f && mesh_distance(mesh, pts[i]) > clearance) inside.push_back(pts[i]);
      ASSERT_GE(inside.size(), 20u) << "part " << k;
      EXPECT_LT(sdf0(*o, to_tensor(inside)).max().item<float>(), 0.f) << "part " << k;
    }

    // Outside: the corners of the box 2 cm beyond the bounds.
    const auto b = o->canonical_bounds();
    std::vector<hg::Vec3f> corners;
    for (int c = 0; c < 8; ++c)
      corners.push_back({(c & 1) ? b.hi.x + 0.02f : b.lo.x - 0.02f, (c & 2) ? b.hi.y + 0.02f : b.lo.y - 0.02f,
                         (c & 4) ? b.hi.z + 0.02f : b.lo.z - 0.02f});
    EXPECT_GT(sdf0(*o, to_tensor(corners)).min().item<float>(), 0.02f);

    // Random points around the object.
    std::vector<hg::Vec3f> pts;
    std::uniform_real_distribution<float> u(0, 1);
    const hg::Vec3f lo = b.lo - hg::Vec3f{0.01f, 0.01f, 0.01f}, ext = b.size() + hg::Vec3f{0.02f, 0.02f, 0.02f};
    for (int i = 0; i < 500; ++i) pts.push_back({lo.x + ext.x * u(rng), lo.y + ext.y * u(rng), lo.z + ext.z * u(rng)});
    const auto wn = hg::winding_numbers(mesh, pts);
    const auto d = sdf0(*o, to_tensor(pts));
    const auto da = d.accessor<float, 1>();
    int checked_in = 0, checked_out = 0;
    for (size_t i = 0; i < pts.size(); ++i) {
      const float ud = mesh_distance(mesh, pts[i]);
      if (ud < margin) continue;
      if (wn[i] > 0.9f) {
        ++checked_in;
        EXPECT_LT(da[i], 0.f) << "point " << pts[i].x << " " << pts[i].y << " " << pts[i].z << " wn " << wn[i];
      } else if (wn[i] < 0.1f) {
        ++checked_out;
        EXPECT_GT(da[i], 0.f) << "point " << pts[i].x << " " << pts[i].y << " " << pts[i].z << " wn " << wn[i];
        if (o->analytic()) EXPECT_NEAR(da[i], ud, 5e-4f);
      }
    }
    EXPECT_GT(checked_out, 80);
    EXPECT_GT(checked_in + checked_out, 250);
  }
}

TEST(ObjectLibrary, WindingNumbersOfTheScannedMeshes) {
  for (const char* name : {"stanfordbunny", "teapot"}) {
    SCOPED_TRACE(name);
    auto o = library().get(name);
    EXPECT_FALSE(o->analytic());
    const hg::TriMesh& m = o->parts()[0].mesh;
    const hg::Vec3f centre{0, 0, 0}, far{0.3f, 0, 0};  // the bounding-box centre is in the body
    EXPECT_NEAR(hg::winding_number(m, centre), 1.0, 0.05);
    EXPECT_NEAR(hg::winding_number(m, far), 0.0, 0.05);
    auto d = sdf0(*o, to_tensor({centre, far}));
    EXPECT_LT(d[0].item<float>(), -0.01f);
    EXPECT_GT(d[1].item<float>(), 0.2f);
  }
  // The teapot is open (edges used by one triangle only), which is why it needs winding numbers.
  const hg::TriMesh& teapot = library().get("teapot")->parts()[0].mesh;
  std::map<std::pair<int, int>, int> edges;
  for (const auto& f : teapot.faces)
    for (int k = 0; k < 3; ++k) ++edges[std::minmax(f[k], f[(k + 1) % 3])];
  EXPECT_GT(std::count_if(edges.begin(), edges.end(), [](const auto& e) { return e.second == 1; }), 100);
}

TEST(ObjectLibrary, ArticulationTurnsTheTopAboutMinusZ) {
  torch::manual_seed(3);
  for (const auto& name : library().names()) {
    SCOPED_TRACE(name);
    auto o = library().get(name);
    const float theta = o->articulated() ? 0.5f * (o->articulation_range()[0] + o->articulation_range()[1]) : 0.f;
    const float c = std::cos(theta), s = std::sin(theta);
    auto eye = torch::eye(3).unsqueeze(0);
    auto posed = o->posed_points(torch::full({1}, theta), eye, torch::zeros({1, 3})).points[0];  // [P,3]
    auto p = o->points();
    auto top = o->point_parts().eq(1);
    // Rotation about (0, 0, -1) by theta: x' = c x + s y, y' = -s x + c y, z' = z.
    auto expected = torch::stack(
        {c * p.select(1, 0) + s * p.select(1, 1), -s * p.select(1, 0) + c * p.select(1, 1), p.select(1, 2)}, 1);
    expected = torch::where(top.unsqueeze(1), expected, p);
    EXPECT_LT((posed - expected).abs().max().item<float>(), 1e-5f);
    if (o->articulated()) {
      EXPECT_GT((posed - p).index({top}).abs().max().item<float>(), 0.01f);  // the top did move
      EXPECT_EQ((posed - p).index({~top}).abs().max().item<float>(), 0.f);   // the bottom did not
      const auto meshes = o->posed_meshes(theta, {}, {});
      const hg::Vec3f v = o->parts()[1].mesh.vertices[0], w = meshes[1].vertices[0];
      EXPECT_NEAR(w.x, c * v.x + s * v.y, 1e-6f);
      EXPECT_NEAR(w.y, -s * v.x + c * v.y, 1e-6f);
      EXPECT_NEAR(w.z, v.z, 1e-6f);
    }

    // A batch of random world poses: the posed surface points stay on the posed surface, and a
    // point 4 mm out along the posed normal is outside.
    const int64_t B = 3;
    auto R = hg::axis_angle_to_matrix(torch::randn({B, 3}));  // [B,3,3]
    auto t = torch::randn({B, 3}) * 0.3;
    auto angle =
        torch::rand({B}) * (o->articulation_range()[1] - o->articulation_range()[0]) + o->articulation_range()[0];
    auto pp = o->posed_points(angle, R, t);
    auto d = o->sdf(pp.points, angle, R, t);  // [B,P]
    EXPECT_LT(d.abs().max().item<float>(), surface_tolerance(*o) + 2e-4f);
    // Normals turn with their part and the object: R A n for the top, R n for the bottom.
    auto A = ho::articulation_rotation(angle);  // [B,3,3]
    auto n = o->normals().unsqueeze(0).expand({B, -1, -1});
    auto turned = torch::where(top.unsqueeze(1), torch::matmul(n, A.transpose(1, 2)), n);
    EXPECT_LT((pp.normals - torch::matmul(turned, R.transpose(1, 2))).abs().max().item<float>(), 1e-5f);
  }
}

TEST(ObjectLibrary, SignedDistanceIsDifferentiable) {
  for (const char* name : {"mug", "laptop", "stanfordbunny", "banana", "wineglass", "scissors"}) {
    SCOPED_TRACE(name);
    auto o = library().get(name);
    const int64_t B = 2;
    auto R = hg::axis_angle_to_matrix(torch::tensor({{0.3, -0.2, 0.5}, {0.0, 0.0, 0.0}}, torch::kFloat64));
    auto t = torch::tensor({{0.1, 0.0, 0.05}, {0.0, 0.0, 0.0}}, torch::kFloat64).requires_grad_(true);
    auto angle = torch::full({B}, o->articulated() ? 0.4 : 0.0, torch::kFloat64);
    auto pp = o->posed_points(angle, R, t.detach());
    // Query 5 mm outside the surface, where the distance is smooth and its gradient the normal.
    auto q = (pp.points + pp.normals * 0.005)
                 .index({torch::indexing::Slice(), torch::indexing::Slice(0, 256)})
                 .detach()
                 .requires_grad_(true);  // [B,256,3]
    auto d = o->sdf(q, angle, R, t);
    EXPECT_LT((d - 0.005).abs().median().item<double>(), 1e-3);
    d.sum().backward();
    auto g = q.grad();
    ASSERT_TRUE(torch::isfinite(g).all().item<bool>());
    EXPECT_GT(g.norm(2, -1).min().item<double>(), 0.5);
    EXPECT_LT(g.norm(2, -1).max().item<double>(), 1.5);
    auto n = pp.normals.index({torch::indexing::Slice(), torch::indexing::Slice(0, 256)});
    EXPECT_GT((g * n).sum(-1).median().item<double>(), 0.9);
    // Moving the object by dt changes the distance by -grad . dt.
    EXPECT_LT((t.grad() + g.sum(1)).abs().max().item<double>(), 1e-6);
    // Finite differences on one point.
    torch::NoGradGuard no_grad;
    const double h = 1e-6;
    for (int axis = 0; axis < 3; ++axis) {
      auto qp = q.detach().clone(), qm = q.detach().clone();
      qp[0][7][axis] += h;
      qm[0][7][axis] -= h;
      const double fd =
          (o->sdf(qp, angle, R, t)[0][7].item<double>() - o->sdf(qm, angle, R, t)[0][7].item<double>()) / (2 * h);
      EXPECT_NEAR(fd, g[0][7][axis].item<double>(), 1e-4) << "axis " << axis;
    }
  }
}

TEST(ObjectLibrary, PlainLoopDistancesMatchTheTensorOnes) {
  // Every object, at random poses and angles across its range, on points from deep inside to
  // well outside: sdf_values gives sdf's numbers.
  torch::manual_seed(11);
  for (const auto& name : library().names()) {
    SCOPED_TRACE(name);
    auto o = library().get(name);
    const int64_t B = 3, N = 400;
    auto R = hg::axis_angle_to_matrix(torch::randn({B, 3}));
    auto t = torch::randn({B, 3}) * 0.1;
    const auto range = o->articulation_range();
    auto angle = o->articulated() ? range[0] + (range[1] - range[0]) * torch::rand({B}) : torch::zeros({B});
    auto pp = o->posed_points(angle, R, t);
    auto pick = torch::randint(pp.points.size(1), {N}, torch::kLong);
    auto q = pp.points.index_select(1, pick) +
             pp.normals.index_select(1, pick) * (torch::rand({B, N, 1}) * 0.06 - 0.02) +
             torch::randn({B, N, 3}) * 0.003;
    auto want = o->sdf(q, angle, R, t);
    auto got = o->sdf_values(q, angle, R, t);
    ASSERT_EQ(got.sizes(), want.sizes());
    EXPECT_LT((got - want).abs().max().item<double>(), 2e-6);
    EXPECT_GT((want < 0).sum().item<int64_t>(), 0);  // the sample reaches inside
    // Capped queries: the exact distance below the cap, the cap above it.
    for (float cap : {0.f, 0.01f}) {
      auto capped = o->sdf_values(q, angle, R, t, cap);
      EXPECT_LT((capped - got.clamp_max(cap)).abs().max().item<double>(), 1e-6) << "cap " << cap;
    }
    // The same points as one list, each naming its pose, in a shuffled order.
    auto pose = torch::arange(B, torch::kLong).unsqueeze(1).expand({B, N}).reshape({-1});
    auto order = torch::randperm(B * N, torch::kLong);
    auto at = o->sdf_values_at(q.reshape({-1, 3}).index_select(0, order), pose.index_select(0, order), angle, R, t);
    EXPECT_TRUE(torch::equal(at, got.reshape({-1}).index_select(0, order)));
    // Surface samples posed in plain loops: posed_points' numbers for the picked samples.
    auto idx = torch::randint(o->points().size(0), {37}, torch::kLong);
    auto posed = o->posed_points_values(idx, angle, R, t);
    EXPECT_LT((posed - pp.points.index_select(1, idx)).abs().max().item<double>(), 1e-6);
  }
  {
    auto o = library().get("laptop");
    auto R = torch::eye(3).unsqueeze(0);
    auto t = torch::zeros({1, 3});
    EXPECT_THROW(o->sdf_values_at(torch::zeros({2, 3}), torch::tensor({0, 1}, torch::kLong), torch::zeros({1}), R, t),
                 hoi::Error);  // pose 1 of one
    EXPECT_THROW(o->posed_points_values(torch::tensor({int64_t{5000}}), torch::zeros({1}), R, t), hoi::Error);
  }
  auto o = library().get("mug");
  auto R = torch::eye(3).unsqueeze(0);
  EXPECT_THROW(o->sdf_values(torch::zeros({1, 4, 3}, torch::kFloat64), torch::zeros({1}), R, torch::zeros({1, 3})),
               hoi::Error);
}

TEST(ObjectLibrary, GridCacheRoundTrips) {
  const auto dir = std::filesystem::temp_directory_path() / ("hoigpt_objects_" + std::to_string(getpid()));
  std::filesystem::remove_all(dir);
  ho::LibraryOptions opts;
  opts.cache_dir = dir.string();
  opts.grid_resolution = 24;  // coarse: the test is about the file, not accuracy
  torch::manual_seed(5);
  auto q = (torch::rand({1, 200, 3}) - 0.5) * 0.2;  // [1,200,3]
  auto zero = torch::zeros({1});
  auto eye = torch::eye(3).unsqueeze(0);
  auto t0 = torch::zeros({1, 3});

  const ho::ObjectLibrary first(opts);
  const std::string path = first.cache_path("teapot");
  EXPECT_EQ(path, (dir / "teapot_sdf_24.safetensors").string());
  EXPECT_FALSE(std::filesystem::exists(path));
  auto d1 = first.get("teapot")->sdf(q, zero, eye, t0);
  ASSERT_TRUE(std::filesystem::exists(path));
  auto file = hoi::io::load_safetensors(path);
  EXPECT_EQ(file.metadata.at("object"), "teapot");
  EXPECT_EQ(file.at("bottom.values").dim(), 3);

  // A second library reads the file back: same distances.
  auto d2 = ho::ObjectLibrary(opts).get("teapot")->sdf(q, zero, eye, t0);
  EXPECT_TRUE(torch::equal(d1, d2));

  // It really reads the file: a valid cache with shifted values is used as it is...
  auto shifted = file.tensors;
  shifted["bottom.values"] = shifted["bottom.values"] + 1.0f;
  hoi::io::save_safetensors(path, shifted, file.metadata);
  auto d3 = ho::ObjectLibrary(opts).get("teapot")->sdf(q, zero, eye, t0);
  EXPECT_LT((d3 - d1 - 1).abs().max().item<float>(), 1e-5f);

  // ...while a corrupt or stale one is rebuilt and rewritten.
  { std::ofstream(path, std::ios::binary | std::ios::trunc) << "not safetensors"; }
  auto d4 = ho::ObjectLibrary(opts).get("teapot")->sdf(q, zero, eye, t0);
  EXPECT_TRUE(torch::equal(d1, d4));
  EXPECT_TRUE(torch::equal(hoi::io::load_safetensors(path).at("bottom.values"), file.at("bottom.values")));
  auto stale = file.metadata;
  stale["digest"] = "0000000000000000";
  hoi::io::save_safetensors(path, shifted, stale);
  auto d5 = ho::ObjectLibrary(opts).get("teapot")->sdf(q, zero, eye, t0);
  EXPECT_TRUE(torch::equal(d1, d5));

  // Without the cache nothing is written.
  opts.use_cache = false;
  opts.cache_dir = (dir / "unused").string();
  ho::ObjectLibrary(opts).get("stanfordbunny")->prepare_sdf();
  EXPECT_FALSE(std::filesystem::exists(dir / "unused"));
  std::filesystem::remove_all(dir);
}

TEST(ObjectLibrary, BuildsEverythingFromScratchQuickly) {
  const auto dir = std::filesystem::temp_directory_path() / ("hoigpt_objects_scratch_" + std::to_string(getpid()));
  std::filesystem::remove_all(dir);
  ho::LibraryOptions opts;
  opts.cache_dir = dir.string();  // empty: every grid is built at the default resolution
  const auto start = std::chrono::steady_clock::now();
  const ho::ObjectLibrary lib(opts);
  lib.prepare_all();
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::cout << "[ timing ] " << lib.names().size() << " objects and their grids from scratch: " << seconds << " s on "
            << at::get_num_threads() << " thread(s)\n";
  EXPECT_LT(seconds, 60.0);
  for (const auto& name : lib.names())  // only the scanned meshes need a grid file
    EXPECT_EQ(std::filesystem::exists(lib.cache_path(name)), !lib.get(name)->analytic()) << name;
  std::filesystem::remove_all(dir);
}

TEST(ObjectLibrary, DescribesObjectsAsJson) {
  auto j = ho::describe(*library().get("mug"));
  EXPECT_EQ(j["name"], "mug");
  EXPECT_EQ(j["category"], "rigid");
  EXPECT_EQ(j["sdf"], "analytic");
  EXPECT_EQ(j["parts"].size(), 1u);
  EXPECT_NEAR(j["size_m"][2].get<double>(), 0.096, 1e-3);
  auto l = ho::describe(*library().get("laptop"));
  EXPECT_EQ(l["category"], "articulated");
  EXPECT_EQ(l["parts"][1]["name"], "top");
  EXPECT_NEAR(l["articulation_range_rad"][1].get<double>(), 2.0, 1e-6);
  EXPECT_EQ(ho::describe(*library().get("teapot"))["sdf"], "grid");
}

TEST(Solids, RejectBadShapes) {
  EXPECT_THROW(ho::Solid::box({0.1f, -1, 0.1f}), hoi::Error);
  EXPECT_THROW(ho::Solid::lathe({{0.01f, 0}, {0.02f, 0.01f}, {0, 0.02f}}), hoi::Error);  // starts off the axis
  EXPECT_THROW(ho::Solid::slab({{0, 0}, {0, 1}, {1, 0}}, 0.01f), hoi::Error);            // clockwise
  EXPECT_THROW(ho::Solid::round_cone(0.05f, 0.01f, 0.02f), hoi::Error);                  // one sphere swallows
  EXPECT_THROW(ho::union_sdf({}, torch::zeros({1, 3})), hoi::Error);
}

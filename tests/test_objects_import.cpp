// Objects from mesh files: .ply (ASCII and binary) and .obj read through the mesh reader, imported
// as rigid and articulated objects whose signed distance is negative inside and positive outside,
// meshes with holes or inward faces, errors that name the file, and user objects in the library.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <set>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/geometry/mesh_file.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/library.h"
#include "hoi/objects/user_objects.h"
#include "test_support.h"

namespace ho = hoi::objects;
namespace hg = hoi::geometry;
namespace fs = std::filesystem;
using hoi::test_support::message_of;

namespace {

fs::path dir(const std::string& name) { return hoi::test_support::scratch_dir("objects_import", name); }

std::string ply_header(const hg::TriMesh& m, const std::string& format) {
  std::ostringstream h;
  h << "ply\nformat " << format << " 1.0\ncomment written by test_objects_import\nelement vertex "
    << m.vertices.size() << "\nproperty float x\nproperty float y\nproperty float z\nelement face " << m.faces.size()
    << "\nproperty list uchar int vertex_indices\nend_header\n";
  return h.str();
}

void write_ascii_ply(const fs::path& path, const hg::TriMesh& m) {
  std::ofstream out(path);
  out << ply_header(m, "ascii");
  for (const auto& v : m.vertices) out << v.x << " " << v.y << " " << v.z << "\n";
  for (const auto& f : m.faces) out << "3 " << f[0] << " " << f[1] << " " << f[2] << "\n";
}

std::string binary_ply(const hg::TriMesh& m) {  // little-endian, as x86 writes it
  std::string s = ply_header(m, "binary_little_endian");
  for (const auto& v : m.vertices) s.append(reinterpret_cast<const char*>(&v), sizeof v);
  for (const auto& f : m.faces) {
    s.push_back(3);
    s.append(reinterpret_cast<const char*>(f.data()), 3 * sizeof(int32_t));
  }
  return s;
}

void write_file(const fs::path& path, const std::string& bytes) {
  std::ofstream out(path, std::ios::binary);
  out << bytes;
}

// A box of `size` whose lowest corner is `lo`, as a Wavefront file of six quads (1-based indices).
std::string obj_box(const hg::Vec3f& lo, const hg::Vec3f& size) {
  std::ostringstream o;
  o << "# a box\no box\n";
  for (int i = 0; i < 8; ++i)
    o << "v " << lo.x + ((i & 1) ? size.x : 0) << " " << lo.y + ((i & 2) ? size.y : 0) << " "
      << lo.z + ((i & 4) ? size.z : 0) << "\n";
  o << "f 1 5 7 3\nf 2 4 8 6\nf 1 2 6 5\nf 3 7 8 4\nf 1 3 4 2\nf 5 6 8 7\n";
  return o.str();
}

hg::TriMesh moved(hg::TriMesh m, const hg::Vec3f& t) { return hg::transformed(m, hg::Mat3f{}, t); }

// Signed distance of world points to `o` at rest, its top at `angle`.
std::vector<float> rest_sdf(const ho::Object& o, const std::vector<hg::Vec3f>& points, float angle = 0) {
  auto p = torch::empty({1, static_cast<int64_t>(points.size()), 3});
  for (size_t i = 0; i < points.size(); ++i)
    for (int c = 0; c < 3; ++c) p[0][i][c] = points[i][c];
  auto R = torch::empty({1, 3, 3});
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) R[0][i][j] = o.rest_rotation().m[i][j];
  auto t = torch::tensor({0.f, 0.f, o.rest_height()}).view({1, 3});
  auto d = o.sdf(p, torch::full({1}, angle), R, t)[0].contiguous();
  return {d.data_ptr<float>(), d.data_ptr<float>() + d.numel()};
}

float lowest_z(const std::vector<hg::TriMesh>& meshes) {
  float z = INFINITY;
  for (const auto& m : meshes)
    for (const auto& v : m.vertices) z = std::min(z, v.z);
  return z;
}

TEST(MeshFile, OtherFormatsWithoutAssimpSayWhatToDo) {
  if (hg::assimp_available()) GTEST_SKIP() << "this build reads other formats through assimp";
  const auto path = dir("no_assimp") / "box.stl";
  write_file(path, "solid box\nendsolid box\n");
  const auto msg = message_of([&] { hg::read_mesh_file(path.string()); });
  EXPECT_NE(msg.find(path.string()), std::string::npos) << msg;
  EXPECT_NE(msg.find(".obj or .ply"), std::string::npos) << msg;
  EXPECT_NE(msg.find("libassimp-dev"), std::string::npos) << msg;
}

// Each triangle as its three corners' coordinates, rotated to start at the smallest, sorted:
// equal lists are the same surface with the same winding, whatever the vertex numbering.
std::vector<std::array<float, 9>> triangle_set(const hg::TriMesh& m) {
  std::vector<std::array<float, 9>> out;
  for (const auto& f : m.faces) {
    std::array<std::array<float, 3>, 3> c;
    for (int k = 0; k < 3; ++k) c[k] = {m.vertices[f[k]].x, m.vertices[f[k]].y, m.vertices[f[k]].z};
    const int first = static_cast<int>(std::min_element(c.begin(), c.end()) - c.begin());
    std::array<float, 9> t;
    for (int k = 0; k < 3; ++k)
      for (int i = 0; i < 3; ++i) t[3 * k + i] = c[(first + k) % 3][i];
    out.push_back(t);
  }
  std::sort(out.begin(), out.end());
  return out;
}

TEST(MeshFile, ObjAndPlyReadersGiveAssimpsSurfaces) {
  if (!hg::assimp_available()) GTEST_SKIP() << "built without assimp (libassimp-dev)";
  const auto d = dir("against_assimp");
  const hg::TriMesh sphere = hg::make_uv_sphere(35.f, 12, 24);
  std::string big_endian = ply_header(sphere, "binary_big_endian");
  const auto put_be = [&](const void* p, size_t n) {
    for (size_t i = n; i-- > 0;) big_endian.push_back(static_cast<const char*>(p)[i]);
  };
  for (const auto& v : sphere.vertices)
    for (int c = 0; c < 3; ++c) {
      const float x = v[c];
      put_be(&x, 4);
    }
  for (const auto& f : sphere.faces) {
    big_endian.push_back(3);
    for (int c = 0; c < 3; ++c) put_be(&f[c], 4);
  }
  write_ascii_ply(d / "ascii.ply", moved(hg::make_box({60, 40, 20}), {100, 200, 10}));
  write_file(d / "little.ply", binary_ply(sphere));
  write_file(d / "big.ply", big_endian);
  write_file(d / "box.obj", obj_box({0, 0, 0}, {60, 30, 20}) + "f 1 1 2\n");
  // Corners with texture and normal numbers, negative numbers, a continued line, and a line,
  // which has no surface. (Polygons past quads are left out: a concave one has several right
  // triangulations, and the two readers need not pick the same.)
  write_file(d / "corners.obj",
             "v 0 0 0\nv 2 0 0\nv 2 1 0\nv 0 1 \\\n 0\nvt 0 0\nvn 0 0 1\nf 1/1/1 2/1/1 3//1 4\n"
             "v 0 0 1\nf -5 -1 -4\nl 1 2\n");
  for (const char* name : {"ascii.ply", "little.ply", "big.ply", "box.obj", "corners.obj"}) {
    SCOPED_TRACE(name);
    const auto path = (d / name).string();
    const auto ours = hg::read_mesh_file(path, {0.001f});
    hg::MeshFileOptions through;
    through.scale = 0.001f;
    through.through_assimp = true;
    const auto theirs = hg::read_mesh_file(path, through);
    EXPECT_EQ(ours.mesh.vertices.size(), theirs.mesh.vertices.size());
    EXPECT_EQ(ours.degenerate_faces, theirs.degenerate_faces);
    EXPECT_EQ(triangle_set(ours.mesh), triangle_set(theirs.mesh));
  }
}

TEST(MeshFile, ConcavePolygonsAreCutIntoTrianglesInsideThem) {
  // An L of three unit squares, listed from a corner whose fan would cover the missing square.
  const auto path = dir("concave") / "ell.obj";
  write_file(path, "v 1 2 0\nv 0 2 0\nv 0 0 0\nv 2 0 0\nv 2 1 0\nv 1 1 0\nf 1 2 3 4 5 6\n");
  const auto f = hg::read_mesh_file(path.string());
  ASSERT_EQ(f.mesh.faces.size(), 4u);
  float area = 0;
  for (const auto& t : f.mesh.faces) {
    const auto n =
        hg::cross(f.mesh.vertices[t[1]] - f.mesh.vertices[t[0]], f.mesh.vertices[t[2]] - f.mesh.vertices[t[0]]);
    EXPECT_GT(n.z, 0) << "a triangle is wound against the polygon";
    area += 0.5f * hg::norm(n);
  }
  EXPECT_NEAR(area, 3.f, 1e-5f);  // a fan from the first corner would cover 4, one triangle wound back
}

TEST(MeshFile, DamagedObjNamesTheLine) {
  const auto path = dir("bad_obj") / "bad.obj";
  const std::string good = "v 0 0 0\nv 1 0 0\nv 0 1 0\n";
  const std::vector<std::pair<std::string, std::string>> cases = {
      {good + "v 1 nope 0\nf 1 2 3\n", "line 4: vertex coordinate 2 is not a finite number"},
      {good + "v 1 1e999 0\nf 1 2 3\n", "line 4: vertex coordinate 2"},
      {good + "v 1 2\nf 1 2 3\n", "line 4: a vertex needs three coordinates"},
      {good + "f 1 0 3\n", "line 4: face corner 2 is not a vertex number"},
      {good + "f 1 2 -4\n", "line 4: face corner 3 counts back 4 vertices"},
      {good + "f 1 2 9\n", "face 1 uses vertex 9 of 3"},
      {good + "f 1 2/x 3 x\n", "line 4: face corner 4"},
  };
  for (const auto& [text, expected] : cases) {
    write_file(path, text);
    const auto msg = message_of([&] { hg::read_mesh_file(path.string()); });
    EXPECT_NE(msg.find(path.string()), std::string::npos) << msg;
    EXPECT_NE(msg.find(expected), std::string::npos) << msg;
  }
}

TEST(MeshFile, ReadsAsciiPly) {
  const auto path = dir("ascii") / "box.ply";
  write_ascii_ply(path, hg::make_box({0.06f, 0.04f, 0.02f}));
  const auto f = hg::read_mesh_file(path.string());
  EXPECT_EQ(f.mesh.vertices.size(), 8u);
  EXPECT_EQ(f.mesh.faces.size(), 12u);
  const auto b = hg::bounds(f.mesh.vertices);
  EXPECT_NEAR(b.lo.x, -0.03f, 1e-6f);
  EXPECT_NEAR(b.hi.y, 0.02f, 1e-6f);
  EXPECT_NEAR(b.hi.z, 0.01f, 1e-6f);
  EXPECT_TRUE(hg::boundary_edges(f.mesh).empty());
}

TEST(MeshFile, ReadsBinaryPlyAndScales) {
  const hg::TriMesh sphere = hg::make_uv_sphere(35.f, 12, 24);  // millimetres
  const auto path = dir("binary") / "ball.ply";
  write_file(path, binary_ply(sphere));
  const auto f = hg::read_mesh_file(path.string(), {0.001f});
  EXPECT_EQ(f.mesh.vertices.size(), sphere.vertices.size());
  EXPECT_EQ(f.mesh.faces.size(), sphere.faces.size());
  EXPECT_EQ(f.degenerate_faces, 0);
  const auto b = hg::bounds(f.mesh.vertices);
  EXPECT_NEAR(b.hi.z, 0.035f, 1e-6f);
  EXPECT_NEAR(b.lo.z, -0.035f, 1e-6f);
}

TEST(MeshFile, ReadsObjTriangulatingQuadsAndDroppingDegenerateFaces) {
  const auto path = dir("obj") / "box.obj";
  write_file(path, obj_box({0, 0, 0}, {60, 30, 20}) + "f 1 1 2\n");  // the last face has no area
  const auto f = hg::read_mesh_file(path.string(), {0.001f});
  EXPECT_EQ(f.mesh.vertices.size(), 8u);
  EXPECT_EQ(f.mesh.faces.size(), 12u);
  const auto s = hg::bounds(f.mesh.vertices).size();
  EXPECT_NEAR(s.x, 0.06f, 1e-6f);
  EXPECT_NEAR(s.y, 0.03f, 1e-6f);
  EXPECT_NEAR(s.z, 0.02f, 1e-6f);
}

TEST(MeshFile, MissingTruncatedAndGarbageFilesNameTheFile) {
  const auto d = dir("bad");
  const std::string missing = (d / "nothere.ply").string();
  auto msg = message_of([&] { hg::read_mesh_file(missing); });
  EXPECT_NE(msg.find(missing), std::string::npos) << msg;
  EXPECT_NE(msg.find("does not exist"), std::string::npos) << msg;

  // Cut anywhere, header included (where assimp alone would hang or abort), a binary file fails.
  const std::string bin = binary_ply(hg::make_box({1, 1, 1}));
  const std::string cut = (d / "cut.ply").string();
  for (size_t n = 0; n < bin.size(); n += 3) {
    write_file(cut, bin.substr(0, n));
    msg = message_of([&] { hg::read_mesh_file(cut); });
    ASSERT_NE(msg.find(cut), std::string::npos) << n << " bytes: " << msg;
  }
  EXPECT_NE(msg.find("export it again"), std::string::npos) << msg;
  // An ASCII file cut after any line before the last fails too, saying where the data ends.
  std::ostringstream ascii;
  write_ascii_ply(d / "full.ply", hg::make_box({1, 1, 1}));
  ascii << std::ifstream(d / "full.ply").rdbuf();
  const std::string text = ascii.str();
  for (size_t n = text.find('\n'); n + 1 < text.size(); n = text.find('\n', n + 1)) {
    write_file(cut, text.substr(0, n + 1));
    msg = message_of([&] { hg::read_mesh_file(cut); });
    ASSERT_NE(msg.find(cut), std::string::npos) << n << " bytes: " << msg;
  }
  EXPECT_NE(msg.find("declares 12 face elements but the data ends at number 12"), std::string::npos) << msg;
  // A face without vertices (assimp would abort on it).
  write_file(cut, text.substr(0, text.rfind("3 ")) + "0\n");
  msg = message_of([&] { hg::read_mesh_file(cut); });
  EXPECT_NE(msg.find("face 12 has no vertices"), std::string::npos) << msg;

  const std::string junk = (d / "junk.ply").string();
  static const char kJunk[] = "\x7f\x01garbage\0\xff\xfe not a mesh";  // with a NUL inside
  write_file(junk, std::string(kJunk, sizeof(kJunk) - 1));
  msg = message_of([&] { hg::read_mesh_file(junk); });
  EXPECT_NE(msg.find(junk), std::string::npos) << msg;

  const std::string empty = (d / "empty.obj").string();
  write_file(empty, "# nothing but a comment\nv 0 0 0\n");
  msg = message_of([&] { hg::read_mesh_file(empty); });
  EXPECT_NE(msg.find(empty), std::string::npos) << msg;
}

TEST(ObjectsImport, RigidObjectHasAnSdfNegativeInsideAndRestsOnTheTable) {
  const auto path = dir("rigid") / "brick.ply";
  write_ascii_ply(path, moved(hg::make_box({60, 40, 20}), {100, 200, 10}));  // millimetres, off centre
  ho::ImportOptions opt;
  opt.name = "brick";
  opt.mesh = path.string();
  opt.scale = 0.001f;
  const auto r = ho::import_object(opt);
  EXPECT_TRUE(r.warnings.empty()) << r.warnings.front();
  ASSERT_EQ(r.parts.size(), 1u);
  EXPECT_EQ(r.parts[0].boundary_edges, 0);
  const auto& o = *r.object;
  EXPECT_EQ(o.category(), ho::Category::rigid);
  EXPECT_NEAR(o.rest_size().x, 0.06f, 1e-5f);
  EXPECT_NEAR(o.rest_size().y, 0.04f, 1e-5f);
  EXPECT_NEAR(o.rest_size().z, 0.02f, 1e-5f);
  EXPECT_NEAR(o.canonical_bounds().center().x, 0, 1e-6f);  // centred like the built-ins
  EXPECT_NEAR(lowest_z(o.rest_meshes()), 0, 1e-6f);        // standing on z = 0
  const auto d = rest_sdf(o, {{0, 0, 0.01f}, {0.02f, 0.01f, 0.005f}, {0, 0, 0.05f}, {0.06f, 0, 0.01f}, {0, 0, -0.01f}});
  EXPECT_LT(d[0], -0.005f);
  EXPECT_LT(d[1], 0);
  EXPECT_NEAR(d[2], 0.03f, 0.003f);
  EXPECT_NEAR(d[3], 0.03f, 0.003f);
  EXPECT_GT(d[4], 0.005f);
  EXPECT_EQ(o.points().size(0), ho::Object::kNumPoints);
}

TEST(ObjectsImport, ArticulatedTopTurnsAboutTheGivenHinge) {
  // A laptop-like pair in metres: base x 0..0.2, z 0..0.02; lid on it, hinged along y at x = 0.
  const auto d = dir("articulated");
  write_file(d / "base.obj", obj_box({0, -0.1f, 0}, {0.2f, 0.2f, 0.02f}));
  write_file(d / "lid.obj", obj_box({0, -0.1f, 0.02f}, {0.2f, 0.2f, 0.01f}));
  ho::ImportOptions opt;
  opt.name = "flipbox";
  opt.bottom = (d / "base.obj").string();
  opt.top = (d / "lid.obj").string();
  opt.axis = "y";
  opt.pivot = {0, 0, 0.02f};
  opt.range = {0, 2};
  const auto r = ho::import_object(opt);
  const auto& o = *r.object;
  ASSERT_TRUE(o.articulated());
  EXPECT_NEAR(o.rest_size().x, 0.2f, 1e-5f);
  EXPECT_NEAR(o.rest_size().z, 0.03f, 1e-5f);
  // The hinge is the canonical z axis: the lid's hinge edge stays put.
  const auto closed = o.rest_meshes(0), open = o.rest_meshes(1.5707964f);
  EXPECT_NEAR(lowest_z(closed), 0, 1e-6f);
  EXPECT_NEAR(hg::bounds(closed[1].vertices).hi.z, 0.03f, 1e-5f);
  EXPECT_NEAR(hg::bounds(open[1].vertices).hi.z, 0.22f, 1e-4f);  // lifted: the far edge points up
  EXPECT_NEAR(hg::bounds(open[0].vertices).hi.z, 0.02f, 1e-5f);  // the base did not move
  // Inside the closed lid; above it once open; inside the opened lid.
  const std::vector<hg::Vec3f> q{{0.1f, 0, 0.025f}, {-0.005f, 0, 0.1f}};
  const auto shut = rest_sdf(o, q, 0), up = rest_sdf(o, q, 1.5707964f);
  EXPECT_LT(shut[0], 0);
  EXPECT_GT(up[0], 0.003f);
  EXPECT_GT(shut[1], 0.003f);
  EXPECT_LT(up[1], 0);
}

TEST(ObjectsImport, MeshWithAHoleWarnsAndKeepsAUsableSdf) {
  hg::TriMesh ball = hg::make_uv_sphere(0.04f, 16, 32);
  ball.faces.erase(ball.faces.begin(), ball.faces.begin() + 8);  // open the north pole
  const auto path = dir("hole") / "open_ball.ply";
  write_file(path, binary_ply(ball));
  ho::ImportOptions opt;
  opt.name = "openball";
  opt.mesh = path.string();
  const auto r = ho::import_object(opt);
  ASSERT_EQ(r.warnings.size(), 1u);
  EXPECT_NE(r.warnings[0].find("not watertight"), std::string::npos) << r.warnings[0];
  EXPECT_NE(r.warnings[0].find("winding numbers"), std::string::npos) << r.warnings[0];
  EXPECT_GT(r.parts[0].boundary_edges, 0);
  EXPECT_NE(r.metadata.at("watertight").find("no"), std::string::npos);
  const float c = r.object->rest_height();  // the ball's centre at rest
  const auto d = rest_sdf(*r.object, {{0, 0, c}, {0.02f, 0, c}, {0.07f, 0, c}, {0, 0, c + 0.06f}});
  EXPECT_LT(d[0], -0.02f);
  EXPECT_LT(d[1], 0);
  EXPECT_GT(d[2], 0.02f);
  EXPECT_GT(d[3], 0.01f);
}

TEST(ObjectsImport, InwardFacesAreTurnedWithAWarning) {
  hg::TriMesh box = hg::make_box({0.05f, 0.05f, 0.05f});
  for (auto& f : box.faces) std::swap(f[1], f[2]);
  const auto path = dir("inward") / "inside_out.ply";
  write_ascii_ply(path, box);
  ho::ImportOptions opt;
  opt.name = "insideout";
  opt.mesh = path.string();
  const auto r = ho::import_object(opt);
  ASSERT_EQ(r.warnings.size(), 1u);
  EXPECT_NE(r.warnings[0].find("wound inward"), std::string::npos) << r.warnings[0];
  EXPECT_TRUE(r.parts[0].flipped);
  EXPECT_LT(rest_sdf(*r.object, {{0, 0, 0.025f}})[0], -0.02f);
}

TEST(ObjectsImport, RefusesBadNamesOptionsAndSuspectUnits) {
  const auto path = dir("names") / "box.ply";
  write_ascii_ply(path, hg::make_box({0.05f, 0.05f, 0.05f}));
  ho::ImportOptions opt;
  opt.mesh = path.string();
  opt.name = "mug";
  EXPECT_NE(message_of([&] { ho::import_object(opt); }).find("'mug' is a built-in object"), std::string::npos);
  opt.name = "bad name";
  EXPECT_NE(message_of([&] { ho::import_object(opt); }).find("--name"), std::string::npos);
  opt.name = "both";
  opt.top = path.string();
  EXPECT_NE(message_of([&] { ho::import_object(opt); }).find("not both"), std::string::npos);
  opt.top.clear();
  opt.up = "w";
  EXPECT_NE(message_of([&] { ho::import_object(opt); }).find("--up 'w'"), std::string::npos);
  opt.up = "z";
  opt.scale = 100;  // a 5 m box
  const auto r = ho::import_object(opt);
  ASSERT_EQ(r.warnings.size(), 1u);
  EXPECT_NE(r.warnings[0].find("--units mm"), std::string::npos) << r.warnings[0];
}

TEST(ObjectsImport, TheLibraryListsAndGetsImportedObjects) {
  const auto d = dir("library");
  const auto objects = d / "objects";
  write_ascii_ply(d / "brick.ply", hg::make_box({0.06f, 0.04f, 0.02f}));
  ho::ImportOptions opt;
  opt.name = "brick";
  opt.mesh = (d / "brick.ply").string();
  const auto r = ho::import_object(opt);
  const std::string file = (objects / "brick.safetensors").string();
  ho::save_user_object(file, *r.object, r.metadata);
  // A dataset's record of a library object (what `data synth` writes) sits beside it and is skipped.
  hoi::io::save_safetensors((objects / "mug.safetensors").string(), {{"points", torch::zeros({4, 3})}},
                            {{"object", "mug"}});

  // The file keeps a dataset's objects/ fields and the meshes.
  const auto st = hoi::io::load_safetensors(file);
  for (const char* k : {"points", "normals", "point_parts", "bottom.vertices", "bottom.faces", "rest_rotation"})
    EXPECT_TRUE(st.has(k)) << k;
  EXPECT_EQ(st.metadata.at("category"), "rigid");
  EXPECT_EQ(st.metadata.at("origin"), "user");
  EXPECT_EQ(st.metadata.at("object"), "brick");

  ho::LibraryOptions lo;
  lo.cache_dir = (d / "cache").string();
  lo.user_dirs = {objects.string()};
  const ho::ObjectLibrary lib(lo);
  EXPECT_EQ(lib.names().back(), "brick");
  EXPECT_TRUE(lib.contains("brick"));
  EXPECT_TRUE(lib.contains("mug"));
  EXPECT_EQ(lib.user_file("brick"), file);
  EXPECT_EQ(lib.user_file("mug"), "");
  const auto o = lib.get("brick");
  EXPECT_EQ(o->description(), "imported from brick.ply");
  EXPECT_TRUE(torch::equal(o->points(), r.object->points()));
  const auto dist = rest_sdf(*o, {{0, 0, 0.01f}, {0, 0, 0.04f}});
  EXPECT_LT(dist[0], 0);
  EXPECT_GT(dist[1], 0.015f);
  EXPECT_EQ(ho::describe(*o)["sdf"], "grid");

  // Without the folder the library is the built-in one.
  EXPECT_FALSE(ho::ObjectLibrary().contains("brick"));

  // A dataset folder (here d, holding objects/) lends its imported objects to the commands that
  // open it; a folder without objects/ adds none.
  ho::LibraryOptions base;
  base.cache_dir = lo.cache_dir;
  const auto dso = ho::dataset_library_options(d.string(), base);
  ASSERT_EQ(dso.user_dirs.size(), 1u);
  EXPECT_EQ(fs::path(dso.user_dirs[0]), objects);
  EXPECT_EQ(dso.cache_dir, lo.cache_dir);
  EXPECT_TRUE(ho::ObjectLibrary(dso).contains("brick"));
  EXPECT_TRUE(ho::dataset_library_options((d / "cache").string()).user_dirs.empty());
}

TEST(ObjectsImport, TheLibraryRefusesCollisionsAndDamagedFiles) {
  const auto d = dir("collide");
  ho::LibraryOptions lo;
  lo.use_cache = false;

  // A built-in object's name.
  const auto clash = d / "clash";
  ho::save_user_object((clash / "cube.safetensors").string(), *ho::ObjectLibrary().get("cube"));
  lo.user_dirs = {clash.string()};
  auto msg = message_of([&] { ho::ObjectLibrary lib(lo); });
  EXPECT_NE(msg.find("built-in object's name"), std::string::npos) << msg;
  EXPECT_NE(msg.find("cube.safetensors"), std::string::npos) << msg;

  // The same name in two folders.
  write_ascii_ply(d / "brick.ply", hg::make_box({0.06f, 0.04f, 0.02f}));
  ho::ImportOptions opt;
  opt.name = "brick";
  opt.mesh = (d / "brick.ply").string();
  const auto r = ho::import_object(opt);
  for (const char* f : {"a", "b"}) ho::save_user_object((d / f / "brick.safetensors").string(), *r.object);
  lo.user_dirs = {(d / "a").string(), (d / "b").string()};
  msg = message_of([&] { ho::ObjectLibrary lib(lo); });
  EXPECT_NE(msg.find("the same name"), std::string::npos) << msg;

  // A record without meshes of an object the library lacks, a truncated file, a missing folder.
  const auto rec = d / "record";
  hoi::io::save_safetensors((rec / "clay.safetensors").string(), {{"points", torch::zeros({4, 3})}});
  lo.user_dirs = {rec.string()};
  msg = message_of([&] { ho::ObjectLibrary lib(lo); });
  EXPECT_NE(msg.find("clay.safetensors' holds no part meshes"), std::string::npos) << msg;

  const auto cut = d / "cut";
  fs::create_directories(cut);
  const std::string bytes = [&] {
    std::ifstream in(d / "a" / "brick.safetensors", std::ios::binary);
    std::stringstream ss;
    ss << in.rdbuf();
    return ss.str();
  }();
  write_file(cut / "brick.safetensors", bytes.substr(0, bytes.size() / 2));
  lo.user_dirs = {cut.string()};
  msg = message_of([&] { ho::ObjectLibrary lib(lo); });
  EXPECT_NE(msg.find((cut / "brick.safetensors").string()), std::string::npos) << msg;

  lo.user_dirs = {(d / "none").string()};
  msg = message_of([&] { ho::ObjectLibrary lib(lo); });
  EXPECT_NE(msg.find("does not exist"), std::string::npos) << msg;
}

TEST(ObjectsImport, ArticulatedObjectsSurviveTheFile) {
  const auto d = dir("roundtrip");
  write_file(d / "base.obj", obj_box({-0.05f, -0.05f, 0}, {0.1f, 0.1f, 0.05f}));
  write_file(d / "cap.obj", obj_box({-0.05f, -0.05f, 0.05f}, {0.1f, 0.1f, 0.01f}));
  ho::ImportOptions opt;
  opt.name = "tin";
  opt.bottom = (d / "base.obj").string();
  opt.top = (d / "cap.obj").string();
  opt.axis = "-x";
  opt.pivot = {0, -0.05f, 0.05f};
  const auto r = ho::import_object(opt);
  const std::string file = (d / "tin.safetensors").string();
  ho::save_user_object(file, *r.object, r.metadata);
  const auto back = ho::load_user_object(file);
  const auto& a = r.object->definition();
  const auto& b = back.definition;
  EXPECT_EQ(b.category, ho::Category::articulated);
  EXPECT_EQ(b.articulation_range, a.articulation_range);
  ASSERT_EQ(b.parts.size(), 2u);
  for (size_t k = 0; k < 2; ++k) {
    EXPECT_EQ(b.parts[k].mesh.faces, a.parts[k].mesh.faces);
    EXPECT_EQ(std::memcmp(b.parts[k].mesh.vertices.data(), a.parts[k].mesh.vertices.data(),
                          a.parts[k].mesh.vertices.size() * sizeof(hg::Vec3f)),
              0);
  }
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) EXPECT_EQ(b.rest_rotation.m[i][j], a.rest_rotation.m[i][j]);
  EXPECT_EQ(back.metadata.at("axis"), "-x");
  // At rest the tin stands as in its files: 6 cm tall, on the table.
  EXPECT_NEAR(r.object->rest_size().z, 0.06f, 1e-5f);
  EXPECT_NEAR(lowest_z(r.object->rest_meshes()), 0, 1e-6f);
}

}  // namespace

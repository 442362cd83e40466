// Checks the render module against known pictures and files: PNG round trips, rasterised
// colours and occlusion, panel layout, the bitmap font, plots, and .glb files read back.
#include <gtest/gtest.h>
#include <tiny_gltf.h>
#include <unistd.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "hoi/core/error.h"
#include "hoi/render/font.h"
#include "hoi/render/glb_writer.h"
#include "hoi/render/image.h"
#include "hoi/render/mesh_sequence.h"
#include "hoi/render/normals.h"
#include "hoi/render/panel_grid.h"
#include "hoi/render/plot.h"
#include "hoi/render/png.h"
#include "hoi/render/rasterizer.h"

namespace fs = std::filesystem;
using namespace hoi::render;
using hoi::geometry::Mat3f;
using hoi::geometry::rotation_about;

namespace {

// A per-test scratch folder, removed afterwards.
class RenderTest : public ::testing::Test {
 protected:
  void SetUp() override {
    dir_ = fs::temp_directory_path() / ("hoigpt_test_render_" + std::to_string(::getpid()) + "_" +
                                        ::testing::UnitTest::GetInstance()->current_test_info()->name());
    fs::create_directories(dir_);
  }
  void TearDown() override { fs::remove_all(dir_); }
  std::string path(const std::string& name) const { return (dir_ / name).string(); }
  fs::path dir_;
};

// An axis-aligned box from lo to hi with outward faces.
TriMesh box_mesh(Vec3f lo, Vec3f hi) {
  TriMesh m;
  for (int i = 0; i < 8; ++i)
    m.vertices.push_back({(i & 1) ? hi.x : lo.x, (i & 2) ? hi.y : lo.y, (i & 4) ? hi.z : lo.z});
  auto quad = [&](int a, int b, int c, int d) {
    m.faces.push_back({a, b, c});
    m.faces.push_back({a, c, d});
  };
  quad(0, 4, 6, 2);
  quad(1, 3, 7, 5);
  quad(0, 1, 5, 4);
  quad(2, 6, 7, 3);
  quad(0, 2, 3, 1);
  quad(4, 5, 7, 6);
  return m;
}

// A square in the plane y = y0, facing -y, centred on (0, y0, 0).
TriMesh quad_mesh(float y0, float half) {
  TriMesh m;
  m.vertices = {{-half, y0, -half}, {half, y0, -half}, {half, y0, half}, {-half, y0, half}};
  m.faces = {{0, 1, 2}, {0, 2, 3}};
  return m;
}

RenderOptions plain_options(int w, int h, Rgb background) {
  RenderOptions o;
  o.width = w;
  o.height = h;
  o.background_top = o.background_bottom = background;
  o.ground = false;
  o.outline = false;
  return o;
}

std::vector<uint8_t> read_bytes(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  return std::vector<uint8_t>((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
}

uint32_t u32_le(const std::vector<uint8_t>& b, size_t at) {
  return uint32_t(b[at]) | uint32_t(b[at + 1]) << 8 | uint32_t(b[at + 2]) << 16 | uint32_t(b[at + 3]) << 24;
}

template <typename F>
void expect_error_containing(F&& f, const std::string& needle) {
  try {
    f();
    ADD_FAILURE() << "expected hoi::Error containing '" << needle << "'";
  } catch (const hoi::Error& e) {
    EXPECT_NE(std::string(e.what()).find(needle), std::string::npos) << e.what();
  }
}

Image test_pattern(int w, int h) {
  Image im(w, h);
  for (int y = 0; y < h; ++y)
    for (int x = 0; x < w; ++x) im.set(x, y, {uint8_t(x * 7 + y), uint8_t(255 - y * 3), uint8_t((x * y) % 256)});
  return im;
}

// Reads accessor `index` of a loaded model as floats.
std::vector<float> accessor_floats(const tinygltf::Model& m, int index) {
  const tinygltf::Accessor& a = m.accessors[index];
  const tinygltf::BufferView& v = m.bufferViews[a.bufferView];
  const int comps = tinygltf::GetNumComponentsInType(a.type);
  std::vector<float> out(a.count * comps);
  std::memcpy(out.data(), m.buffers[v.buffer].data.data() + v.byteOffset + a.byteOffset, out.size() * 4);
  return out;
}

// Two hands (4-vertex tetrahedra moving per frame) and a two-part object, three frames.
MeshSequence three_frame_sequence() {
  MeshSequence seq;
  seq.fps = 10;
  for (int side = 0; side < 2; ++side) {
    HandTrack h;
    h.name = side == 0 ? "left_hand" : "right_hand";
    h.color = side == 0 ? colors::left_hand : colors::right_hand;
    h.faces = {{0, 2, 1}, {0, 1, 3}, {1, 2, 3}, {0, 3, 2}};
    for (int t = 0; t < 3; ++t) {
      float s = side == 0 ? -1.0f : 1.0f;
      h.frames.push_back({{s * 0.1f, 0.01f * t, 0.1f},
                          {s * 0.1f + 0.02f, 0.0f, 0.1f + 0.003f * t * t},
                          {s * 0.1f, 0.02f, 0.1f},
                          {s * 0.1f + 0.005f * t, 0.01f, 0.13f - 0.002f * t}});
    }
    seq.hands.push_back(h);
  }
  for (int k = 0; k < 2; ++k) {
    PartTrack p;
    p.name = k == 0 ? "bottom" : "top";
    p.color = k == 0 ? colors::object : colors::object_top;
    p.mesh = box_mesh({-0.05f, -0.03f, 0.0f}, {0.05f, 0.03f, 0.02f + 0.01f * k});
    for (int t = 0; t < 3; ++t)
      p.poses.push_back({rotation_about(Vec3f{0, 0, 1}, 0.4f * t + k), {0.01f * t, 0.0f, 0.02f * k}});
    seq.parts.push_back(p);
  }
  return seq;
}

}  // namespace

// ---- PNG --------------------------------------------------------------------------------------

TEST_F(RenderTest, PngRoundTripKeepsSizeAndPixels) {
  if (!have_libpng()) GTEST_SKIP() << "built without libpng: read_png is unavailable";
  const Image im = test_pattern(37, 23);
  write_png(path("pattern.png"), im);
  const Image back = read_png(path("pattern.png"));
  ASSERT_EQ(back.width, 37);
  ASSERT_EQ(back.height, 23);
  EXPECT_EQ(back.pixels, im.pixels);
  EXPECT_EQ(back.at(5, 3), (Rgb{38, 246, 15}));
  EXPECT_FALSE(fs::exists(path("pattern.png") + ".tmp" + std::to_string(::getpid())));
}

TEST_F(RenderTest, StoredEncoderWritesAValidPng) {
  // 300 x 100 x 3 + 100 filter bytes = 90100 bytes: two stored deflate blocks.
  const Image im = test_pattern(300, 100);
  const std::vector<uint8_t> png = encode_png_stored(im);
  const uint8_t signature[8] = {0x89, 'P', 'N', 'G', '\r', '\n', 0x1A, '\n'};
  ASSERT_GT(png.size(), 90100u);
  EXPECT_EQ(std::memcmp(png.data(), signature, 8), 0);
  EXPECT_EQ(std::memcmp(png.data() + 12, "IHDR", 4), 0);
  EXPECT_EQ(png[16 + 3], 44);  // width 300 = 0x12C, big-endian
  EXPECT_EQ(png[16 + 2], 1);
  if (!have_libpng()) GTEST_SKIP() << "built without libpng: cannot decode to compare pixels";
  const Image back = decode_png(png, "stored encoding");
  ASSERT_EQ(back.width, 300);
  ASSERT_EQ(back.height, 100);
  EXPECT_EQ(back.pixels, im.pixels);
}

TEST_F(RenderTest, WritePngToUnwritablePathNamesThePath) {
  write_png(path("blocker"), Image(2, 2));  // a file where the folder would have to be
  const std::string bad = path("blocker/out.png");
  expect_error_containing([&] { write_png(bad, Image(4, 4)); }, bad);
  expect_error_containing([&] { read_png(path("missing.png")); }, "missing.png");
}

// ---- rasteriser -------------------------------------------------------------------------------

TEST_F(RenderTest, BoxInTheCentreHasItsColourAndCornersStayBackground) {
  const Rgb background{20, 180, 30};
  const Rgb red{200, 40, 40};
  Scene scene{{{box_mesh({-0.05f, -0.05f, -0.05f}, {0.05f, 0.05f, 0.05f}), red}}};
  Camera cam;
  cam.eye = {0.3f, -0.4f, 0.25f};
  cam.target = {0, 0, 0};
  const Image im = render(scene, cam, plain_options(96, 80, background));
  ASSERT_EQ(im.width, 96);
  ASSERT_EQ(im.height, 80);
  const Rgb c = im.at(48, 40);
  EXPECT_GT(c.r, 80);
  EXPECT_LT(c.g, c.r / 2);
  EXPECT_LT(c.b, c.r / 2);
  for (auto [x, y] : {std::pair{0, 0}, {95, 0}, {0, 79}, {95, 79}}) EXPECT_EQ(im.at(x, y), background);
}

TEST_F(RenderTest, NearerQuadOccludesFartherOneInEitherDrawOrder) {
  const Rgb red{220, 30, 30}, blue{30, 30, 220}, background{255, 255, 255};
  Camera cam;
  cam.eye = {0, -1, 0};
  cam.target = {0, 0, 0};
  const SceneMesh near_quad{quad_mesh(-0.2f, 0.1f), red};  // small, in front
  const SceneMesh far_quad{quad_mesh(0.2f, 0.3f), blue};   // large, behind
  for (const Scene& scene : {Scene{{near_quad, far_quad}}, Scene{{far_quad, near_quad}}}) {
    const Image im = render(scene, cam, plain_options(64, 64, background));
    const Rgb centre = im.at(32, 32), side = im.at(32 + 18, 32);
    EXPECT_GT(centre.r, 2 * centre.b);
    EXPECT_GT(side.b, 2 * side.r);
  }
}

TEST_F(RenderTest, FramedBoxFillsTheViewWithoutTouchingTheBorder) {
  const Rgb background{255, 255, 255};
  Scene scene{{{box_mesh({0.0f, 0.0f, 0.0f}, {0.3f, 0.1f, 0.05f}), colors::object}}};
  const Image im = render(scene, plain_options(120, 90, background), ViewOptions{});
  int covered = 0, border = 0;
  for (int y = 0; y < im.height; ++y)
    for (int x = 0; x < im.width; ++x)
      if (im.at(x, y) != background) {
        ++covered;
        border += (x == 0 || y == 0 || x == im.width - 1 || y == im.height - 1);
      }
  EXPECT_EQ(border, 0);
  EXPECT_GT(covered, im.width * im.height / 5);
}

TEST_F(RenderTest, GroundAndShadowDrawUnderTheScene) {
  Scene scene{{{box_mesh({-0.05f, -0.05f, 0.0f}, {0.05f, 0.05f, 0.1f}), colors::object}}};
  RenderOptions o;
  o.width = o.height = 96;
  const Image with_ground = render(scene, o, ViewOptions{});
  o.ground = false;
  const Image without = render(scene, o, ViewOptions{});
  // Without ground the bottom row is the plain background gradient; with it, the ground.
  EXPECT_EQ(without.at(48, 95), without.at(2, 95));
  EXPECT_NE(with_ground.at(48, 95), without.at(48, 95));
  EXPECT_NE(with_ground.at(2, 95), without.at(2, 95));
}

TEST_F(RenderTest, BadMeshAndCameraAreReported) {
  TriMesh bad = quad_mesh(0, 0.1f);
  bad.faces.push_back({0, 1, 9});
  Camera cam;
  expect_error_containing([&] { render(Scene{{{bad, colors::object}}}, cam); }, "indexes vertex 9");
  cam.eye = cam.target;
  expect_error_containing([&] { render(Scene{}, cam); }, "eye and target coincide");
}

TEST_F(RenderTest, CreaseSplitGivesABoxHardEdges) {
  const TriMesh box = box_mesh({0, 0, 0}, {1, 1, 1});
  const ShadedMesh hard = split_at_creases(box, 40);
  EXPECT_EQ(hard.positions.size(), 24u);  // 6 faces x 4 corners
  EXPECT_EQ(hard.indices.size(), 36u);
  for (const Vec3f& n : hard.normals) EXPECT_NEAR(std::fabs(n.x) + std::fabs(n.y) + std::fabs(n.z), 1.0f, 1e-6f);
  const ShadedMesh smooth = split_at_creases(box, 180);
  EXPECT_EQ(smooth.positions.size(), 8u);
}

// ---- panels and font --------------------------------------------------------------------------

TEST_F(RenderTest, FilmstripIsPanelsTimesPanelSize) {
  std::vector<Panel> panels;
  for (int i = 0; i < 3; ++i)
    panels.push_back({Scene{{{box_mesh({0.1f * i, 0, 0}, {0.1f * i + 0.05f, 0.05f, 0.05f}), colors::object}}},
                      "frame " + std::to_string(i)});
  PanelGridOptions o;
  o.render.width = 64;
  o.render.height = 56;
  const Image row = render_panels(panels, o);
  EXPECT_EQ(row.width, 3 * 64);
  EXPECT_EQ(row.height, 56);
  o.tile.columns = 2;
  o.tile.title = "grid";
  o.framing = Framing::per_panel;
  const Image grid = render_panels(panels, o);
  EXPECT_EQ(grid.width, 2 * 64);
  EXPECT_EQ(grid.height, 2 * 56 + title_band_height(o.tile));
  EXPECT_GT(title_band_height(o.tile), 0);
  // The empty fourth cell keeps the sheet's background.
  EXPECT_EQ(grid.at(64 + 32, title_band_height(o.tile) + 56 + 20), o.tile.background);
}

TEST_F(RenderTest, EvenlySpacedFramesIncludeFirstAndLast) {
  EXPECT_EQ(evenly_spaced(10, 4), (std::vector<int>{0, 3, 6, 9}));
  EXPECT_EQ(evenly_spaced(3, 8), (std::vector<int>{0, 1, 2}));
  EXPECT_EQ(evenly_spaced(5, 1), (std::vector<int>{0}));
}

TEST_F(RenderTest, FontDrawsLettersAndNotSpaces) {
  auto inked = [](const Image& im) {
    int n = 0;
    for (int y = 0; y < im.height; ++y)
      for (int x = 0; x < im.width; ++x) n += im.at(x, y) != colors::white;
    return n;
  };
  Image a(20, 20), space(20, 20);
  draw_text(a, 2, 2, "A", colors::black, 2);
  draw_text(space, 2, 2, " ", colors::black, 2);
  EXPECT_EQ(inked(a), 18 * 4);  // 'A' has 18 lit cells, each 2x2 at scale 2
  EXPECT_EQ(inked(space), 0);
  EXPECT_EQ(a.at(2 + 2, 2), colors::black);  // top bar of 'A' starts at column 1
  EXPECT_EQ(text_width("AB", 1), 11);
  EXPECT_EQ(glyph('\t'), glyph('?'));
  EXPECT_EQ(fit_text("a long label", text_width("a lo..", 1), 1), "a lo..");
}

// ---- plots ------------------------------------------------------------------------------------

TEST_F(RenderTest, PlotDrawsTheSeriesColour) {
  const Rgb red{250, 0, 0};
  Series s{"loss", {}, {}, red};
  for (int i = 0; i < 50; ++i) {
    s.xs.push_back(i);
    s.ys.push_back(std::exp(-0.1 * i));
  }
  for (bool log_y : {false, true}) {
    PlotOptions o;
    o.log_y = log_y;
    o.title = "loss";
    write_png(path("plot.png"), plot({s}, o));
    if (!have_libpng()) continue;
    const Image im = read_png(path("plot.png"));
    EXPECT_EQ(im.width, o.width);
    EXPECT_EQ(im.height, o.height);
    int n = 0;
    for (int y = 0; y < im.height; ++y)
      for (int x = 0; x < im.width; ++x) n += im.at(x, y) == red;
    EXPECT_GT(n, 300) << "log_y = " << log_y;
  }
}

TEST_F(RenderTest, PlotRejectsMismatchedAndEmptySeries) {
  expect_error_containing([] { plot({Series{"bad", {1, 2}, {1}}}); }, "series 'bad'");
  PlotOptions o;
  o.log_y = true;
  expect_error_containing([&] { plot({Series{"neg", {1, 2}, {-1, 0}}}, o); }, "logarithmic");
}

// ---- .glb -------------------------------------------------------------------------------------

TEST_F(RenderTest, GlbOfThreeFramesReadsBackAndReconstructsFrames) {
  const MeshSequence seq = three_frame_sequence();
  const std::string file = path("seq.glb");
  write_glb(file, seq);

  // Container: magic, version, total length, 4-byte aligned JSON and BIN chunks.
  const std::vector<uint8_t> bytes = read_bytes(file);
  ASSERT_GE(bytes.size(), 28u);
  EXPECT_EQ(std::memcmp(bytes.data(), "glTF", 4), 0);
  EXPECT_EQ(u32_le(bytes, 4), 2u);
  EXPECT_EQ(u32_le(bytes, 8), bytes.size());
  const uint32_t json_len = u32_le(bytes, 12);
  EXPECT_EQ(u32_le(bytes, 16), 0x4E4F534Au);  // "JSON"
  EXPECT_EQ(json_len % 4, 0u);
  EXPECT_EQ(u32_le(bytes, 20 + json_len + 4), 0x004E4942u);  // "BIN\0"

  tinygltf::TinyGLTF loader;
  tinygltf::Model m;
  std::string err, warn;
  ASSERT_TRUE(loader.LoadBinaryFromFile(&m, &err, &warn, file)) << err;
  EXPECT_EQ(m.nodes.size(), 5u);  // 2 hands + 2 parts + root
  EXPECT_EQ(m.meshes.size(), 4u);
  EXPECT_EQ(m.materials.size(), 4u);
  ASSERT_EQ(m.animations.size(), 1u);
  EXPECT_EQ(m.animations[0].channels.size(), 6u);  // 2 weights + 2 x (translation, rotation)
  EXPECT_EQ(m.scenes.size(), 1u);
  for (const auto& v : m.bufferViews) EXPECT_EQ(v.byteOffset % 4, 0u);

  // Hands: base + target (t - 1) = frame t; weights are one-hot, STEP.
  for (int h = 0; h < 2; ++h) {
    const tinygltf::Primitive& prim = m.meshes[h].primitives[0];
    ASSERT_EQ(prim.targets.size(), 2u);
    const tinygltf::Accessor& pos = m.accessors[prim.attributes.at("POSITION")];
    EXPECT_EQ(pos.count, 4u);
    EXPECT_EQ(pos.minValues.size(), 3u);
    EXPECT_EQ(pos.maxValues.size(), 3u);
    EXPECT_EQ(m.accessors[prim.indices].count, 12u);
    const std::vector<float> base = accessor_floats(m, prim.attributes.at("POSITION"));
    for (int t = 1; t < 3; ++t) {
      const int target = prim.targets[t - 1].at("POSITION");
      EXPECT_EQ(m.accessors[target].minValues.size(), 3u);
      const std::vector<float> delta = accessor_floats(m, target);
      for (int v = 0; v < 4; ++v) {
        const Vec3f& want = seq.hands[h].frames[t][v];
        EXPECT_NEAR(base[3 * v] + delta[3 * v], want.x, 1e-6);
        EXPECT_NEAR(base[3 * v + 1] + delta[3 * v + 1], want.y, 1e-6);
        EXPECT_NEAR(base[3 * v + 2] + delta[3 * v + 2], want.z, 1e-6);
      }
    }
  }
  const tinygltf::AnimationChannel& wc = m.animations[0].channels[0];
  EXPECT_EQ(wc.target_path, "weights");
  const tinygltf::AnimationSampler& ws = m.animations[0].samplers[wc.sampler];
  EXPECT_EQ(ws.interpolation, "STEP");
  EXPECT_EQ(accessor_floats(m, ws.output), (std::vector<float>{0, 0, 1, 0, 0, 1}));
  EXPECT_EQ(accessor_floats(m, ws.input), (std::vector<float>{0.0f, 0.1f, 0.2f}));
  EXPECT_EQ(m.accessors[ws.input].maxValues, (std::vector<double>{double(0.2f)}));

  // Parts: translation keyframes match, rotation keyframes are the input rotations.
  for (const auto& ch : m.animations[0].channels) {
    if (ch.target_path == "weights") continue;
    const int k = ch.target_node - 2;
    ASSERT_TRUE(k == 0 || k == 1);
    const std::vector<float> out = accessor_floats(m, m.animations[0].samplers[ch.sampler].output);
    EXPECT_EQ(m.animations[0].samplers[ch.sampler].interpolation, "LINEAR");
    if (ch.target_path == "translation") {
      ASSERT_EQ(out.size(), 9u);
      EXPECT_NEAR(out[6], seq.parts[k].poses[2].translation.x, 1e-7);
      EXPECT_NEAR(out[8], seq.parts[k].poses[2].translation.z, 1e-7);
    } else {
      ASSERT_EQ(ch.target_path, "rotation");
      ASSERT_EQ(out.size(), 12u);
      const float angle = 0.4f * 2 + k;  // about z: q = (0, 0, sin(a/2), cos(a/2)) up to sign
      EXPECT_NEAR(std::fabs(out[8 + 2]), std::fabs(std::sin(angle / 2)), 1e-6);
      EXPECT_NEAR(std::fabs(out[8 + 3]), std::fabs(std::cos(angle / 2)), 1e-6);
      EXPECT_NEAR(out[8], 0.0f, 1e-6);
    }
  }
}

TEST_F(RenderTest, GlbErrorsNameTheTrackAndThePath) {
  MeshSequence seq = three_frame_sequence();
  write_png(path("blocker"), Image(2, 2));  // a file where the folder would have to be
  const std::string bad = path("blocker/seq.glb");
  expect_error_containing([&] { write_glb(bad, seq); }, bad);
  seq.parts[1].poses.pop_back();
  expect_error_containing([&] { write_glb(path("seq.glb"), seq); }, "object part 'top' has 2 frames");
  seq = three_frame_sequence();
  seq.hands[0].frames[1].pop_back();
  expect_error_containing([&] { write_glb(path("seq.glb"), seq); }, "hand 'left_hand' frame 1 has 3 vertices");
  EXPECT_FALSE(fs::exists(path("seq.glb")));
}

TEST_F(RenderTest, SequenceFilmstripShowsEvenlySpacedFrames) {
  const MeshSequence seq = three_frame_sequence();
  const Scene s2 = frame_scene(seq, 2);
  ASSERT_EQ(s2.meshes.size(), 4u);
  EXPECT_NEAR(s2.meshes[0].mesh.vertices[3].x, -0.1f + 0.01f, 1e-7);
  EXPECT_EQ(s2.meshes[2].color, colors::object);
  PanelGridOptions o;
  o.render.width = 80;
  o.render.height = 72;
  const Image strip = render_filmstrip(seq, 3, o);
  EXPECT_EQ(strip.width, 3 * 80);
  EXPECT_EQ(strip.height, 72);
  expect_error_containing([&] { frame_scene(seq, 3); }, "frame 3 is outside");
}

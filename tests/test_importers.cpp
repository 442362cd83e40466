// Captured data sets in and out: MANO parameters <-> hands, the world frame, and a synthetic data
// set written in ARCTIC's layout and imported back.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "hoi/core/files.h"
#include "hoi/data/dataset.h"
#include "hoi/geometry/rotation.h"
#include "hoi/hand/hand_model.h"
#include "hoi/importers/arctic.h"
#include "hoi/importers/grab.h"
#include "hoi/importers/mano_params.h"
#include "hoi/importers/world_frame.h"
#include "hoi/io/npy.h"
#include "hoi/io/npz.h"
#include "hoi/io/pickle.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/library.h"
#include "fake_mano.h"
#include "test_support.h"

namespace fs = std::filesystem;
namespace geo = hoi::geometry;
using namespace hoi;
using hoi::test_support::message_of;

namespace {

torch::Tensor rot_axis(const torch::Tensor& angle, int axis) {  // [T] -> [T, 3, 3]
  auto aa = torch::zeros({angle.size(0), 3});
  aa.select(1, axis).copy_(angle);
  return geo::axis_angle_to_matrix(aa);
}

// An object lifted off the table and turned, two hands reaching for it with moving fingers:
// `T` frames at 20 fps, the object resting at first (lowest point on z = 0).
data::HoiSequence lifted(const objects::Object& object, int64_t T, float phase, double fps = 20.0) {
  auto s = torch::arange(T, torch::kFloat) / static_cast<float>(T - 1);  // 0..1
  auto ease = s * s * (3 - 2 * s);
  auto angle = object.articulated() ? 0.9f * ease : torch::zeros({T});
  geo::Mat3f rest = object.rest_rotation();
  auto R0 = torch::empty({3, 3});
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) R0[i][j] = rest.m[i][j];
  auto R = torch::matmul(rot_axis(0.6f * ease + phase, 2), R0.expand({T, 3, 3}));
  auto t = torch::stack({0.1f * ease, -0.05f * ease, object.rest_height() + 0.15f * ease}, 1);
  auto hand_rot = [&](float sign) {
    auto aa = torch::zeros({T, 16, 3});
    aa.select(1, 0).select(1, 0).copy_(sign * (0.3f + 0.5f * s));
    aa.select(1, 0).select(1, 2).copy_(0.2f * torch::sin(6 * s + phase));
    for (int j = 1; j < 16; ++j) aa.select(1, j).select(1, 2).copy_(0.4f * ease + 0.02f * j);
    return geo::axis_angle_to_matrix(aa);
  };
  auto lt = t + torch::stack({-0.12f + 0.02f * torch::sin(5 * s), torch::zeros({T}), 0.05f * torch::ones({T})}, 1);
  auto rt = t + torch::stack({0.12f * torch::ones({T}), 0.01f * torch::cos(4 * s), 0.06f * torch::ones({T})}, 1);
  return data::HoiSequence::from_components(hand_rot(1), lt, hand_rot(-1), rt, angle, R, t, object.name(), fps);
}

// The angle between rotations [.., 3, 3] in degrees.
torch::Tensor angle_deg(const torch::Tensor& A, const torch::Tensor& B) {
  auto c = (torch::matmul(A.transpose(-1, -2), B).diagonal(0, -2, -1).sum(-1) - 1) / 2;
  return torch::acos(c.clamp(-1, 1)) * (180.0 / M_PI);
}

torch::Tensor world(const data::HoiSequence& s, const torch::Tensor& t) { return t + s.origin.to(torch::kFloat); }

// The world position of the object's bounding-box centre per frame (importers centre rigid meshes anew).
torch::Tensor centre_in_world(const data::HoiSequence& q, const objects::Object& o) {
  const auto c = o.canonical_bounds().center();
  return torch::matmul(q.object_rotation(), torch::tensor({c.x, c.y, c.z})) + world(q, q.object_translation());
}

// Hands and object of `back` against `original`, frame by frame, in millimetres and degrees.
void expect_same_motion(const data::HoiSequence& back, const objects::Object& back_object,
                        const data::HoiSequence& original, const objects::Object& original_object,
                        const std::string& what) {
  ASSERT_EQ(back.n_frames(), original.n_frames()) << what;
  for (Side s : {Side::kLeft, Side::kRight}) {
    const float mm = (world(back, back.hand_translation(s)) - world(original, original.hand_translation(s)))
                         .norm(2, 1).max().item<float>() * 1000.f;
    EXPECT_LT(mm, 1.f) << what << " wrist";
    EXPECT_LT(angle_deg(back.hand_rotations(s), original.hand_rotations(s)).max().item<float>(), 1.f) << what;
  }
  EXPECT_LT(angle_deg(back.object_rotation(), original.object_rotation()).max().item<float>(), 1.f) << what;
  EXPECT_LT((back.object_articulation() - original.object_articulation()).abs().max().item<float>(), 0.0175f) << what;
  const float obj_mm =
      (centre_in_world(back, back_object) - centre_in_world(original, original_object)).norm(2, 1).max().item<float>() *
      1000.f;
  EXPECT_LT(obj_mm, 1.f) << what << " object";
}

// Three lifted sequences (a box twice, a mug) in train, test and val.
void write_source_dataset(const fs::path& dir, const objects::ObjectLibrary& library) {
  data::DatasetWriter w(dir.string());
  const std::vector<std::tuple<std::string, int64_t, std::string>> seqs = {
      {"box", 41, "train"}, {"mug", 36, "test"}, {"box", 30, "val"}};
  int k = 0;
  for (const auto& [name, T, split] : seqs) {
    data::SequenceInfo info;
    info.id = "seq" + std::to_string(k);
    info.split = split;
    info.captions = {"A hand lifts the " + name + "."};
    w.add(info, lifted(*library.get(name), T, 0.3f * static_cast<float>(k++)));
  }
  w.finish();
}

// A folder with the stand-in MANO arrays of both hands.
fs::path fake_mano_dir() {
  const auto dir = test_support::scratch_dir("importers", "mano");
  io::save_safetensors((dir / "MANO_RIGHT.safetensors").string(), test_support::fake_mano_arrays());
  io::save_safetensors((dir / "MANO_LEFT.safetensors").string(), test_support::fake_mano_arrays_left());
  return dir;
}

}  // namespace

TEST(Mano, ParametersRoundTripThroughHands) {
  const auto mano = importers::ManoConversion::load("");
  EXPECT_FALSE(mano.exact());
  const int64_t T = 5;
  importers::ManoParams p{torch::randn({T, 3}) * 0.5, torch::randn({T, 45}) * 0.3, torch::randn({T, 3}) * 0.2,
                          torch::zeros({10})};
  auto h = importers::hand_from_mano(p, Side::kRight, mano, true, "test");
  // MANO's wrist: trans + J_0 (mean shape).
  EXPECT_TRUE(torch::allclose(h.wrist - p.trans, importers::mean_shape_rest_wrist(Side::kRight).expand({T, 3})));
  auto back = importers::mano_from_hand(h, Side::kRight, mano, true, torch::zeros({10}));
  EXPECT_LT((back.trans - p.trans).abs().max().item<float>(), 1e-6);
  auto R1 = geo::axis_angle_to_matrix(back.pose.view({T, 15, 3})), R0 = geo::axis_angle_to_matrix(p.pose.view({T, 15, 3}));
  EXPECT_LT((R1 - R0).abs().max().item<float>(), 1e-4);
  // Bad shapes name the array.
  importers::ManoParams bad = p;
  bad.pose = torch::zeros({T, 44});
  EXPECT_NE(message_of([&] { importers::hand_from_mano(bad, Side::kRight, mano, true, "x.mano.npy['right']"); })
                .find("x.mano.npy['right']: 'pose' has shape"),
            std::string::npos);
  EXPECT_NE(message_of([] { importers::ManoConversion::load("/nonexistent-mano"); }).find("is not a folder"),
            std::string::npos);
}

TEST(WorldFrame, UpRotationsAndTheLiftEstimate) {
  for (const std::string a : {"x", "-x", "y", "-y", "z", "-z"}) {
    auto R = importers::up_rotation(a, "--up");
    EXPECT_NEAR(torch::det(R).item<float>(), 1.f, 1e-6) << a;
    auto v = torch::zeros({3});
    v[a.back() - 'x'] = a[0] == '-' ? -1.f : 1.f;
    EXPECT_TRUE(torch::allclose(R.matmul(v), torch::tensor({0.f, 0.f, 1.f}))) << a;
    EXPECT_EQ(importers::nearest_axis_name(v), a);
  }
  EXPECT_NE(message_of([] { importers::up_rotation("up", "--up"); }).find("--up 'up' is not an axis"), std::string::npos);
  // Objects lifted along -y, carried both ways along x and z.
  std::vector<torch::Tensor> tracks;
  for (int k = 0; k < 4; ++k) {
    auto s = torch::linspace(0, 1, 50);
    auto lift = 0.2f * torch::sin(s * M_PI);
    tracks.push_back(torch::stack({(k % 2 ? 0.15f : -0.15f) * s, -lift, (k < 2 ? 0.1f : -0.1f) * s}, 1));
  }
  EXPECT_EQ(importers::estimate_up_axis(tracks).axis, "-y");
  EXPECT_NE(message_of([] { importers::estimate_up_axis({torch::zeros({10, 3})}); }).find("pass --up"),
            std::string::npos);
}

TEST(Arctic, ExportThenImportGivesTheSequencesBack) {
  if (!test_support::have_webxr_assets()) GTEST_SKIP() << "WebXR hand assets missing: run `make setup`";
  const auto src = test_support::scratch_dir("importers", "src");
  const auto root = test_support::scratch_dir("importers", "release");
  const auto out = test_support::scratch_dir("importers", "imported");
  objects::ObjectLibrary library;
  write_source_dataset(src, library);
  std::ostringstream log;
  importers::ArcticExportOptions eo;
  eo.data = src.string();
  eo.out = root.string();
  eo.subject = "s07";
  eo.up = "-y";
  const auto exported = importers::export_arctic(eo, log);
  ASSERT_EQ(exported.names.size(), 3u);
  EXPECT_EQ(exported.names[0].second, "s07/box_use_01");
  EXPECT_EQ(exported.names[1].second, "s07/mug_grab_01");
  EXPECT_TRUE(fs::exists(root / "raw_seqs" / "s07" / "box_use_01.object.npy"));
  EXPECT_TRUE(fs::exists(root / "meta" / "object_vtemplates" / "box" / "top.obj"));
  EXPECT_TRUE(fs::exists(root / "meta" / "object_vtemplates" / "mug" / "mesh.obj"));
  // The release's layout: a pickled dict per hand, [T, 7] object tracks at 30 fps, in mm.
  const auto mano = io::load_npy((root / "raw_seqs" / "s07" / "box_use_01.mano.npy").string());
  EXPECT_EQ(mano.at("right").at("pose").tensor().sizes(), (std::vector<int64_t>{61, 45}));
  const auto track = io::load_npy_tensor((root / "raw_seqs" / "s07" / "box_use_01.object.npy").string());
  EXPECT_EQ(track.sizes(), (std::vector<int64_t>{61, 7}));

  importers::ArcticImportOptions io;
  io.root = root.string();
  io.out = out.string();
  io.split_file = (root / "splits_json" / "protocol_hoigpt.json").string();
  const auto report = importers::import_arctic(io, log);
  EXPECT_EQ(report.up, "-y") << log.str();
  EXPECT_EQ(report.sequences, 3);
  objects::ObjectLibrary imported(objects::dataset_library_options(out.string()));
  EXPECT_EQ(imported.user_display("arctic_box"), "box");  // captions and prompts say "box"
  const auto ds = data::Dataset::open(out.string(), {imported.names().begin(), imported.names().end()});
  EXPECT_EQ(ds.validate_all(), 3u);
  const auto srcds = data::Dataset::open(src.string(), {library.names().begin(), library.names().end()});
  for (const auto& [id, key] : exported.names) {
    const auto original = srcds.load(id);
    const std::string new_id = key.substr(0, 3) + "_" + key.substr(4);
    const auto& info = ds.info(new_id);
    EXPECT_EQ(info.split, srcds.info(id).split) << key;
    EXPECT_EQ(info.fps, 20.0);
    EXPECT_FALSE(info.captions.empty());
    const auto back = ds.load(new_id);
    EXPECT_EQ(back.object, "arctic_" + original.object);
    expect_same_motion(back, *imported.get(back.object), original, *library.get(original.object), key);
  }
}

TEST(Arctic, MissingTruncatedAndMisShapedFilesNameTheFile) {
  const auto root = test_support::scratch_dir("importers", "broken");
  std::ostringstream log;
  importers::ArcticImportOptions io;
  io.root = root.string();
  io.out = (root / "out").string();
  EXPECT_NE(message_of([&] { importers::import_arctic(io, log); }).find("holds no raw_seqs/"), std::string::npos);
  const auto dir = root / "raw_seqs" / "s01";
  fs::create_directories(dir);
  auto dict = io::PyValue::dict();
  io::save_npy_object((dir / "box_grab_01.mano.npy").string(), dict);
  EXPECT_NE(message_of([&] { importers::import_arctic(io, log); }).find("box_grab_01.object.npy' is missing"),
            std::string::npos);
  io::save_npy((dir / "box_grab_01.object.npy").string(), torch::zeros({10, 6}));
  io.up = "z";
  EXPECT_NE(message_of([&] { importers::import_arctic(io, log); }).find("expected [frames, 7]"), std::string::npos);
  // A truncated .npy names the file.
  io::save_npy((dir / "box_grab_01.object.npy").string(), torch::zeros({10, 7}));
  const auto bytes = read_file((dir / "box_grab_01.object.npy").string());
  write_file_atomic((dir / "box_grab_01.object.npy").string(), bytes.substr(0, bytes.size() / 2));
  EXPECT_NE(message_of([&] { importers::import_arctic(io, log); }).find("box_grab_01.object.npy"), std::string::npos);
  // An unknown subject and a bad split file.
  io.subjects = {"s09"};
  EXPECT_NE(message_of([&] { importers::import_arctic(io, log); }).find("no subject folder raw_seqs/s09"),
            std::string::npos);
}

TEST(Grab, ImportReadsTheReleaseLayoutAt120Fps) {
  if (!test_support::have_webxr_assets()) GTEST_SKIP() << "WebXR hand assets missing: run `make setup`";
  const auto root = test_support::scratch_dir("importers", "grab");
  const auto out = test_support::scratch_dir("importers", "grab_imported");
  objects::ObjectLibrary library;
  const auto mug = library.get("mug");
  // The mug's mesh as GRAB ships its meshes: ASCII PLY, metres, in the frame its poses refer to.
  fs::create_directories(root / "tools" / "object_meshes" / "contact_meshes");
  {
    const auto& m = mug->parts().front().mesh;
    std::ostringstream ply;
    ply << "ply\nformat ascii 1.0\nelement vertex " << m.vertices.size()
        << "\nproperty float x\nproperty float y\nproperty float z\nelement face " << m.faces.size()
        << "\nproperty list uchar int vertex_indices\nend_header\n";
    ply.precision(9);
    for (const auto& v : m.vertices) ply << v.x << ' ' << v.y << ' ' << v.z << '\n';
    for (const auto& f : m.faces) ply << "3 " << f[0] << ' ' << f[1] << ' ' << f[2] << '\n';
    write_file_atomic((root / "tools" / "object_meshes" / "contact_meshes" / "mug.ply").string(), ply.str());
  }
  // 2 s at 120 fps in a y-up world; frames 0, 6, 12 … are the 20-fps sequence's.
  const auto at120 = lifted(*mug, 241, 0.2f, 120.0), at20 = lifted(*mug, 41, 0.2f, 20.0);
  const auto E = importers::up_rotation("y", "--up").transpose(0, 1);  // z up -> y up
  auto aa = [](const torch::Tensor& R) { return geo::matrix_to_axis_angle(R).contiguous(); };
  auto params = [](std::vector<std::pair<std::string, torch::Tensor>> kv) {
    auto d = io::PyValue::dict();
    for (auto& [k, v] : kv) d.set(k, io::PyValue::array(v));
    return d;
  };
  std::vector<std::pair<std::string, io::PyValue>> members;
  members.emplace_back("framerate", io::PyValue::real(120.0));
  members.emplace_back("n_frames", io::PyValue::integer(241));
  members.emplace_back("obj_name", io::PyValue::str("mug"));
  members.emplace_back("motion_intent", io::PyValue::str("lift"));
  const int64_t T = at120.n_frames();
  // A hand as GRAB fits it: transl = wrist - J_0 of the subject's shape (`rest` [3] or [T, 3]).
  auto hand_of = [&](Side s, const torch::Tensor& rest) {
    auto R = at120.hand_rotations(s).clone();
    R.select(1, 0).copy_(torch::matmul(E, R.select(1, 0)));
    auto wrist = torch::matmul(world(at120, at120.hand_translation(s)), E.transpose(0, 1));
    auto hand = io::PyValue::dict();
    hand.set("params", params({{"global_orient", aa(R.select(1, 0))},
                               {"hand_pose", torch::zeros({T, 24})},
                               {"transl", (wrist - rest).contiguous()},
                               {"fullpose", aa(R.narrow(1, 1, 15)).reshape({T, 45})}}));
    hand.set("vtemp", io::PyValue::str(std::string("tools/subject_meshes/male/s1_") +
                                       (s == Side::kLeft ? "lhand" : "rhand") + ".ply"));
    return hand;
  };
  for (Side s : {Side::kLeft, Side::kRight})
    members.emplace_back(s == Side::kLeft ? "lhand" : "rhand", hand_of(s, importers::mean_shape_rest_wrist(s)));
  auto obj = io::PyValue::dict();
  auto Ro = torch::matmul(E, at120.object_rotation());
  obj.set("params", params({{"global_orient", aa(Ro.transpose(-1, -2))},  // GRAB: x R(aa) on rows
                            {"transl", torch::matmul(world(at120, at120.object_translation()), E.transpose(0, 1)).contiguous()}}));
  obj.set("object_mesh", io::PyValue::str("tools/object_meshes/contact_meshes/mug.ply"));
  members.emplace_back("object", obj);
  fs::create_directories(root / "grab" / "s1");
  io::save_npz((root / "grab" / "s1" / "mug_lift_1.npz").string(), members, io::npz_deflate_available());

  std::ostringstream log;
  importers::GrabImportOptions go;
  go.root = root.string();
  go.out = out.string();
  const auto report = importers::import_grab(go, log);
  EXPECT_EQ(report.up, "y") << log.str();
  ASSERT_EQ(report.sequences, 1);
  objects::ObjectLibrary imported(objects::dataset_library_options(out.string()));
  const auto ds = data::Dataset::open(out.string(), {imported.names().begin(), imported.names().end()});
  const auto& info = ds.info("s1_mug_lift_1");
  EXPECT_EQ(info.fps, 20.0);
  ASSERT_FALSE(info.captions.empty());
  EXPECT_NE(info.captions[0].find("mug"), std::string::npos) << info.captions[0];
  const auto back = ds.load("s1_mug_lift_1");
  EXPECT_EQ(back.object, "grab_mug");
  expect_same_motion(back, *imported.get("grab_mug"), at20, *mug, "grab");
  // With MANO, the wrist is transl + J_0 of the betas GRAB fitted to each subject's hand template.
  {
    const auto mano_dir = fake_mano_dir();
    const auto mano = importers::ManoConversion::load(mano_dir.string());
    fs::create_directories(root / "tools" / "subject_meshes" / "male");
    for (auto& [k, v] : members) {
      if (k != "lhand" && k != "rhand") continue;
      const Side s = k == "lhand" ? Side::kLeft : Side::kRight;
      const auto betas = torch::randn({10}) * 2;
      io::save_npy((root / "tools" / "subject_meshes" / "male" / ("s1_" + k + "_betas.npy")).string(), betas);
      const auto rest = mano.rest_wrist(s, betas, T);
      ASSERT_GT((rest[0] - importers::mean_shape_rest_wrist(s)).norm().item<float>(), 0.002f)
          << "the betas must move J_0 for this check to tell them apart";
      v = hand_of(s, rest);
    }
    io::save_npz((root / "grab" / "s1" / "mug_lift_1.npz").string(), members, false);
    const auto out3 = test_support::scratch_dir("importers", "grab_betas");
    auto with_mano = go;
    with_mano.out = out3.string();
    with_mano.mano_dir = mano_dir.string();
    std::ostringstream log3;
    const auto r3 = importers::import_grab(with_mano, log3);
    for (const auto& w : r3.warnings) EXPECT_EQ(w.find("betas"), std::string::npos) << w;
    objects::ObjectLibrary lib3(objects::dataset_library_options(out3.string()));
    const auto ds3 = data::Dataset::open(out3.string(), {lib3.names().begin(), lib3.names().end()});
    expect_same_motion(ds3.load("s1_mug_lift_1"), *lib3.get("grab_mug"), at20, *mug, "grab with betas");
    // A missing betas file is a warning, and the wrist falls back to the mean shape.
    fs::remove(root / "tools" / "subject_meshes" / "male" / "s1_rhand_betas.npy");
    with_mano.out = test_support::scratch_dir("importers", "grab_nobetas").string();
    const auto r4 = importers::import_grab(with_mano, log3);
    EXPECT_TRUE(std::any_of(r4.warnings.begin(), r4.warnings.end(), [](const std::string& w) {
      return w.find("s1_rhand_betas.npy' is missing") != std::string::npos;
    }));
  }
  // PCA-only hands need MANO's components.
  const auto out2 = test_support::scratch_dir("importers", "grab_pca");
  for (auto& [k, v] : members)
    if (k == "rhand") {
      auto d = io::PyValue::dict();
      d.set("params", params({{"global_orient", torch::zeros({T, 3})}, {"hand_pose", torch::zeros({T, 24})},
                              {"transl", torch::zeros({T, 3})}}));
      v = d;
    }
  io::save_npz((root / "grab" / "s1" / "mug_lift_1.npz").string(), members, false);
  go.out = out2.string();
  EXPECT_NE(message_of([&] { importers::import_grab(go, log); }).find("pass --mano DIR"), std::string::npos);
}

TEST(Grab, CaptionsNameTheIntentAndTheHands) {
  auto c = importers::grab_captions("pass", "mug", false, true);
  ASSERT_EQ(c.size(), 3u);
  EXPECT_EQ(c[1], "The right hand passes the mug across the table.");
  c = importers::grab_captions("lift", "alarmclock", true, true);
  EXPECT_EQ(c[0], "Both hands lift the alarm clock off the table and put it back down.");
  c = importers::grab_captions("squeeze", "toothpaste", true, false);
  EXPECT_EQ(c[0], "The left hand uses the toothpaste to squeeze.");
}

TEST(Mano, TheChosenHandIsAnchoredAtTheWrist) {
  const auto dir = fake_mano_dir();
  EXPECT_NE(message_of([] { hand::set_hand_choice({"robot", ""}); }).find("not a hand model"), std::string::npos);
  EXPECT_NE(message_of([] { hand::set_hand_choice({"mano", ""}); }).find("--hand mano needs --mano DIR"),
            std::string::npos);
  EXPECT_NE(message_of([] { hand::set_hand_choice({"mano", "/nonexistent-mano"}); }).find("hand convert-mano"),
            std::string::npos);
  hand::set_hand_choice({"mano", dir.string()});
  for (Side s : {Side::kLeft, Side::kRight}) {
    auto m = hand::load_chosen_hand(s);
    EXPECT_EQ(m->kind(), "mano");
    EXPECT_EQ(m->num_vertices(), 778);
    const auto w = torch::tensor({{0.1f, -0.2f, 0.3f}});
    auto rot = geo::axis_angle_to_matrix(torch::randn({1, 16, 3}) * 0.3);
    EXPECT_TRUE(torch::allclose(m->forward(rot, w).joints[0][0], w[0], 1e-5, 1e-6));  // the wrist where it is put
  }
  hand::set_hand_choice({});
  EXPECT_EQ(hand::load_chosen_hand(Side::kRight)->kind(), "webxr");
}

TEST(Arctic, WithManoExportAndImportCarryHandsMeanAndJ0) {
  const auto src = test_support::scratch_dir("importers", "src_mano");
  const auto root = test_support::scratch_dir("importers", "release_mano");
  const auto root0 = test_support::scratch_dir("importers", "release_plain");
  const auto out = test_support::scratch_dir("importers", "imported_mano");
  const auto mano_dir = fake_mano_dir();
  objects::ObjectLibrary library;
  write_source_dataset(src, library);
  std::ostringstream log;
  importers::ArcticExportOptions eo;
  eo.data = src.string();
  eo.out = root0.string();
  importers::export_arctic(eo, log);
  eo.out = root.string();
  eo.mano_dir = mano_dir.string();
  const auto exported = importers::export_arctic(eo, log);
  // The fits are relative to hands_mean, and trans is the wrist less the fake model's J_0.
  const auto mano = importers::ManoConversion::load(mano_dir.string());
  const auto plain = io::load_npy((root0 / "raw_seqs" / "s01" / "box_use_01.mano.npy").string());
  const auto with = io::load_npy((root / "raw_seqs" / "s01" / "box_use_01.mano.npy").string());
  for (Side s : {Side::kLeft, Side::kRight}) {
    const std::string k = s == Side::kLeft ? "left" : "right";
    auto d = plain.at(k).at("pose").tensor() - with.at(k).at("pose").tensor();
    EXPECT_TRUE(torch::allclose(d, mano.hands_mean(s).expand_as(d), 1e-4, 1e-5)) << k;
    auto j0 = plain.at(k).at("trans").tensor() - with.at(k).at("trans").tensor();  // J_0(fake) - J_0(mean)
    auto want = mano.rest_wrist(s, torch::zeros({10}), 1)[0] - importers::mean_shape_rest_wrist(s);
    EXPECT_TRUE(torch::allclose(j0, want.expand_as(j0), 1e-5, 1e-6)) << k;
  }
  importers::ArcticImportOptions io;
  io.root = root.string();
  io.out = out.string();
  io.mano_dir = mano_dir.string();
  io.split_file = (root / "splits_json" / "protocol_hoigpt.json").string();
  const auto report = importers::import_arctic(io, log);
  EXPECT_TRUE(report.warnings.empty() || report.warnings[0].find("no --mano") == std::string::npos);
  objects::ObjectLibrary imported(objects::dataset_library_options(out.string()));
  const auto ds = data::Dataset::open(out.string(), {imported.names().begin(), imported.names().end()});
  const auto srcds = data::Dataset::open(src.string(), {library.names().begin(), library.names().end()});
  for (const auto& [id, key] : exported.names) {
    const auto back = ds.load(key.substr(0, 3) + "_" + key.substr(4));
    expect_same_motion(back, *imported.get(back.object), srcds.load(id), *library.get(srcds.load(id).object), key);
  }
}

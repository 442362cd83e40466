#include "hoi/importers/arctic.h"

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <iomanip>
#include <map>
#include <set>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/progress.h"
#include "hoi/data/dataset.h"
#include "hoi/geometry/rotation.h"
#include "hoi/importers/common.h"
#include "hoi/importers/mano_params.h"
#include "hoi/importers/world_frame.h"
#include "hoi/io/npy.h"
#include "hoi/io/pickle.h"
#include "hoi/objects/library.h"
#include "hoi/objects/user_objects.h"

namespace hoi::importers {

namespace fs = std::filesystem;
namespace geo = hoi::geometry;

namespace {

// One sequence of the release.
struct SeqFile {
  std::string subject, name, object, action;  // "s01", "box_grab_01", "box", "grab"
  fs::path mano, object_npy;
  std::string key() const { return subject + "/" + name; }
};

// The folder holding raw_seqs/ and meta/: ROOT itself, or ROOT/arctic_data/data, or ROOT/data.
fs::path find_root(const std::string& root) {
  std::error_code ec;
  for (const fs::path& p : {fs::path(root), fs::path(root) / "arctic_data" / "data", fs::path(root) / "data"})
    if (fs::is_directory(p / "raw_seqs", ec)) return p;
  throw Error("data import arctic: '" + root +
              "' holds no raw_seqs/ folder (nor arctic_data/data/raw_seqs/); give --root the release's data "
              "folder, where raw_seqs/ and meta/ are (unzip the MoCap and meta downloads there)");
}

std::vector<SeqFile> list_sequences(const fs::path& root, const std::vector<std::string>& subjects) {
  std::vector<SeqFile> out;
  std::vector<fs::path> dirs;
  for (const auto& e : fs::directory_iterator(root / "raw_seqs"))
    if (e.is_directory()) dirs.push_back(e.path());
  std::sort(dirs.begin(), dirs.end());
  std::set<std::string> wanted(subjects.begin(), subjects.end()), found;
  const std::string suffix = ".mano.npy";
  for (const auto& dir : dirs) {
    const std::string subject = dir.filename().string();
    if (!wanted.empty() && !wanted.count(subject)) continue;
    found.insert(subject);
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(dir)) {
      const auto f = e.path().filename().string();
      if (e.is_regular_file() && f.size() > suffix.size() && f.compare(f.size() - suffix.size(), suffix.size(), suffix) == 0)
        files.push_back(e.path());
    }
    std::sort(files.begin(), files.end());
    for (const auto& f : files) {
      SeqFile s;
      s.subject = subject;
      const auto file = f.filename().string();
      s.name = file.substr(0, file.size() - suffix.size());
      const auto last = s.name.rfind('_');
      const auto second = last == std::string::npos || last == 0 ? std::string::npos : s.name.rfind('_', last - 1);
      check(second != std::string::npos && second > 0,
            "'" + f.string() + "': the name is not <object>_<action>_<NN> as ARCTIC names its sequences");
      s.object = s.name.substr(0, second);
      s.action = s.name.substr(second + 1, last - second - 1);
      s.mano = f;
      s.object_npy = dir / (s.name + ".object.npy");
      check(fs::exists(s.object_npy), "'" + s.object_npy.string() + "' is missing (every " + suffix +
                                          " needs its .object.npy next to it); unzip the MoCap download again");
      out.push_back(std::move(s));
    }
  }
  for (const auto& s : wanted)
    check(found.count(s), "data import arctic: no subject folder raw_seqs/" + s + " under '" + root.string() + "'");
  return out;
}

// The object track [T, 7] (articulation, axis-angle, translation in mm) as float32.
torch::Tensor read_object_track(const fs::path& path) {
  auto t = io::load_npy_tensor(path.string());
  check(t.dim() == 2 && t.size(1) == 7 && t.size(0) > 1,
        "'" + path.string() + "' has shape " + c10::str(t.sizes()) +
            ", expected [frames, 7] (articulation, axis-angle rotation, translation in mm)");
  t = t.to(torch::kFloat);
  check(t.isfinite().all().item<bool>(), "'" + path.string() + "' holds NaN or infinite values");
  return t.contiguous();
}

ManoParams read_hand(const io::PyValue& dict, const std::string& side, const std::string& source) {
  const auto* h = dict.find(side);
  check(h != nullptr && h->is_dict(), source + ": no '" + side + "' dict (ARCTIC's .mano.npy holds 'right' and "
                                                   "'left', each with rot, pose, trans and shape)");
  auto get = [&](const char* key) {
    const auto* v = h->find(key);
    check(v != nullptr && v->is_array(), source + "['" + side + "']: no '" + key + "' array");
    return v->tensor().to(torch::kFloat);
  };
  return {get("rot"), get("pose"), get("trans"), get("shape")};
}

// Three paraphrases for an action of the release, naming the hands measured in contact.
std::vector<std::string> captions_for(const std::string& action, const std::string& object, bool left, bool right) {
  const auto c = CaptionSubject::of(left, right);
  const std::string& who = c.who;
  auto v = [&](const std::string& verb) { return c.verb(verb); };
  const std::string o = display_name(object);
  if (action == "use")
    return {who + " " + v("open") + " and " + v("close") + " the " + o + ".",
            who + " " + v("use") + " the " + o + ", moving its top part back and forth.",
            who + " " + v("operate") + " the " + o + ", opening it and closing it again."};
  if (action == "grab")
    return {who + " " + v("pick") + " up the " + o + " and " + v("move") + " it around.",
            who + " " + v("lift") + " the " + o + ", " + v("turn") + " it in the air and " + v("put") + " it down.",
            who + " " + v("grab") + " the " + o + " and " + v("hold") + " it up."};
  return {who + " " + v("handle") + " the " + o + " (" + action + ").", who + " " + v("work") + " with the " + o + ".",
          who + " " + v("interact") + " with the " + o + "."};
}

// Per-frame velocity of a track [T, ...] (central differences, one-sided at the ends), per frame.
torch::Tensor frame_velocity(const torch::Tensor& x) {
  const int64_t T = x.size(0);
  if (T == 1) return torch::zeros_like(x);
  auto v = torch::empty_like(x);
  v.narrow(0, 0, 1).copy_(x.narrow(0, 1, 1) - x.narrow(0, 0, 1));
  v.narrow(0, T - 1, 1).copy_(x.narrow(0, T - 1, 1) - x.narrow(0, T - 2, 1));
  if (T > 2) v.narrow(0, 1, T - 2).copy_((x.narrow(0, 2, T - 2) - x.narrow(0, 0, T - 2)) * 0.5);
  return v;
}

// Body-frame angular velocity per frame of rotations [T, n, 3, 3] (axis-angle per frame).
torch::Tensor frame_angular_velocity(const torch::Tensor& R) {
  const int64_t T = R.size(0);
  if (T == 1) return torch::zeros({T, R.size(1), 3});
  auto rel = [&](int64_t a, int64_t b, int64_t n) {  // log(R_a^T R_b) for n frames
    return geo::matrix_to_axis_angle(torch::matmul(R.narrow(0, a, n).transpose(-1, -2), R.narrow(0, b, n)));
  };
  auto w = torch::empty({T, R.size(1), 3});
  w.narrow(0, 0, 1).copy_(rel(0, 1, 1));
  w.narrow(0, T - 1, 1).copy_(rel(T - 2, T - 1, 1));
  if (T > 2) w.narrow(0, 1, T - 2).copy_((rel(1, 2, T - 2) - rel(1, 0, T - 2)) * 0.5);
  return w;
}

// 20-fps samples -> 30 fps: sample j sits at 2j/3 frames; it is its nearest frame k moved by
// (2j/3 - k) frames of that frame's velocity. Odd frames fall midway between two samples whose
// offsets cancel, so a linear / slerp 30 -> 20 fps resampling returns every frame.
struct Upsample {
  std::vector<int64_t> nearest;
  std::vector<float> offset;  // in 20-fps frames: 0 or +-1/3
  explicit Upsample(int64_t T) {
    const int64_t M = static_cast<int64_t>(std::ceil(1.5 * static_cast<double>(T - 1) - 1e-9)) + 1;
    for (int64_t j = 0; j < M; ++j) {
      const double u = 2.0 * static_cast<double>(j) / 3.0;
      const int64_t k = std::min<int64_t>(T - 1, static_cast<int64_t>(std::llround(u)));
      nearest.push_back(k);
      offset.push_back(static_cast<float>(u - static_cast<double>(k)));
    }
  }
  torch::Tensor index() const { return torch::tensor(nearest, torch::kLong); }
  torch::Tensor shift() const { return torch::tensor(offset, torch::kFloat); }
  torch::Tensor linear(const torch::Tensor& x) const {  // [T, ...]
    auto v = frame_velocity(x).index_select(0, index()), base = x.index_select(0, index());
    auto s = shift();
    for (int64_t d = 1; d < x.dim(); ++d) s = s.unsqueeze(-1);
    return (base + v * s).contiguous();
  }
  torch::Tensor rotation(const torch::Tensor& R) const {  // [T, n, 3, 3]
    auto w = frame_angular_velocity(R).index_select(0, index()) * shift().view({-1, 1, 1});
    return torch::matmul(R.index_select(0, index()), geo::axis_angle_to_matrix(w)).contiguous();
  }
};

void write_obj(const fs::path& path, const geo::TriMesh& mesh, float scale) {
  std::ostringstream out;
  out << std::setprecision(9) << "# written by hoigpt data export arctic (millimetres)\n";
  for (const auto& v : mesh.vertices) out << "v " << v.x * scale << ' ' << v.y * scale << ' ' << v.z * scale << '\n';
  for (const auto& f : mesh.faces) out << "f " << f[0] + 1 << ' ' << f[1] + 1 << ' ' << f[2] + 1 << '\n';
  write_file_atomic(path.string(), out.str());
}

}  // namespace

ImportReport import_arctic(const ArcticImportOptions& o, std::ostream& log) {
  check_new_dataset(o.out, "data import arctic");
  check(o.fps > 0 && std::isfinite(o.fps), "data import arctic: --fps must be positive");
  const fs::path root = find_root(o.root);
  auto files = list_sequences(root, o.subjects);
  check(!files.empty(), "data import arctic: no *.mano.npy under '" + (root / "raw_seqs").string() + "'");
  if (o.max_sequences > 0 && static_cast<int64_t>(files.size()) > o.max_sequences) files.resize(o.max_sequences);
  const auto splits = SplitFile::read(o.split_file);
  ImportReport report;

  // Object tracks first: they fix the up axis and the objects' articulation ranges.
  std::vector<torch::Tensor> tracks, positions;
  for (const auto& f : files) tracks.push_back(read_object_track(f.object_npy));
  for (const auto& t : tracks) positions.push_back(t.narrow(1, 4, 3) / 1000.0);
  report.up = choose_up_axis(o.up, positions, "data import arctic", log);
  const torch::Tensor W = up_rotation(report.up, "--up");  // release world -> z up

  const auto mano = ManoConversion::load(o.mano_dir);
  if (!mano.exact())
    report.warnings.push_back(
        "no --mano: wrists use MANO's mean-shape J_0 (a few mm off for other shapes) and the finger poses lack "
        "MANO's hands_mean, which ARCTIC's fits (flat_hand_mean=False) are relative to, so fingers are "
        "approximate; pass --mano DIR with MANO_RIGHT/LEFT.safetensors for exact hands");

  // The objects, from the release's meshes.
  std::map<std::string, ReleaseObject> imported;
  for (size_t i = 0; i < files.size(); ++i) {
    const auto& name = files[i].object;
    if (imported.count(name)) continue;
    const fs::path dir = root / "meta" / "object_vtemplates" / name;
    objects::ImportOptions io;
    io.name = "arctic_" + name;
    io.scale = 0.001f;
    io.axis = "z";
    if (fs::exists(dir / "top.obj") && fs::exists(dir / "bottom.obj")) {
      io.top = (dir / "top.obj").string();
      io.bottom = (dir / "bottom.obj").string();
    } else {
      check(fs::exists(dir / "mesh.obj"), "'" + dir.string() + "' holds neither top.obj + bottom.obj nor mesh.obj; "
                                          "unzip the release's meta download (meta/object_vtemplates/)");
      io.mesh = (dir / "mesh.obj").string();
    }
    float lo = 0, hi = 0;
    for (size_t k = 0; k < files.size(); ++k)
      if (files[k].object == name) {
        lo = std::min(lo, tracks[k].select(1, 0).min().item<float>());
        hi = std::max(hi, tracks[k].select(1, 0).max().item<float>());
      }
    io.range = {lo - 0.02f, std::max(hi + 0.02f, lo + 0.1f)};
    // Up at rest: the object's axis that points up in its first frame.
    io.up = upward_axis(torch::matmul(W, geo::axis_angle_to_matrix(tracks[i][0].narrow(0, 1, 3))));
    io.description = "ARCTIC's " + display_name(name) + " (meta/object_vtemplates/" + name + ")";
    io.display = display_name(name);
    imported.emplace(name, import_release_object(io, o.out, report.warnings));
    report.objects.push_back(io.name);
  }

  const auto contact_hands = ContactHands::load(o.mano_dir);
  data::DatasetWriter writer(o.out);
  Progress progress("data import arctic", static_cast<int64_t>(files.size()), "sequences", &log);
  for (size_t i = 0; i < files.size(); ++i) {
    const auto& f = files[i];
    const auto& im = imported.at(f.object);
    const auto source = "'" + f.mano.string() + "'";
    const auto dict = io::load_npy(f.mano.string());
    check(dict.is_dict(), source + " does not hold a dict (ARCTIC's .mano.npy is a pickled dict of 'right' and 'left')");
    const auto& track = tracks[i];
    const int64_t T = track.size(0);
    CapturedSequence c;
    c.fps = o.fps;
    for (Side s : {Side::kLeft, Side::kRight}) {
      const std::string key = s == Side::kLeft ? "left" : "right";
      auto p = read_hand(dict, key, source);
      check(p.rot.dim() == 2 && p.rot.size(0) == T, source + "['" + key + "']: " +
                                                        std::to_string(p.rot.dim() == 2 ? p.rot.size(0) : 0) +
                                                        " frames, but the .object.npy has " + std::to_string(T));
      c.hands[s == Side::kLeft ? 0 : 1] = hand_from_mano(p, s, mano, /*add_hands_mean=*/true, source + "['" + key + "']");
    }
    c.angle = track.select(1, 0);
    c.R = geo::axis_angle_to_matrix(track.narrow(1, 1, 3));
    c.t = track.narrow(1, 4, 3) / 1000.0;
    const auto seq = place_in_world(c, W, im, source);
    const auto contact = measure_contact(seq, *im.object, contact_hands);
    const auto info = release_info("arctic", f.subject, f.name, splits.split(f.subject, f.name), f.action,
                                   captions_for(f.action, f.object, contact[0], contact[1]), contact, seq.n_frames());
    writer.add(info, seq);
    ++report.splits[info.split];
    progress.advance(1, f.key());
  }
  progress.finish();
  writer.finish();
  report.sequences = static_cast<int64_t>(files.size());
  return report;
}

ArcticExportReport export_arctic(const ArcticExportOptions& o, std::ostream& log) {
  check(!o.out.empty(), "data export arctic: --out ROOT is required");
  check(!o.subject.empty() && o.subject.find('/') == std::string::npos,
        "data export arctic: --subject must be a folder name such as s01");
  objects::ObjectLibrary library(objects::dataset_library_options(o.data));
  const std::set<std::string> known(library.names().begin(), library.names().end());
  const auto ds = data::Dataset::open(o.data, known);
  std::vector<data::SequenceInfo> infos;
  if (o.ids.empty()) {
    infos = ds.sequences();
  } else {
    for (const auto& id : o.ids) infos.push_back(ds.info(id));
  }
  check(!infos.empty(), "data export arctic: '" + o.data + "' has no sequences to write");
  const torch::Tensor E = up_rotation(o.up, "--up").transpose(0, 1);  // z up -> the written world
  const auto mano = ManoConversion::load(o.mano_dir);
  const fs::path root(o.out), seqs = root / "raw_seqs" / o.subject;
  fs::create_directories(seqs);
  fs::create_directories(root / "splits_json");
  std::map<std::string, int> counters;
  std::set<std::string> written_objects;
  nlohmann::json split_lists = {{"train", nlohmann::json::array()}, {"val", nlohmann::json::array()},
                                {"test", nlohmann::json::array()}};
  ArcticExportReport report;
  Progress progress("data export arctic", static_cast<int64_t>(infos.size()), "sequences", &log);
  for (const auto& info : infos) {
    const auto seq = ds.load(info.id);
    const auto object = library.get(seq.object);
    check(seq.object.find('_') == std::string::npos,
          "data export arctic: object '" + seq.object + "' has '_' in its name, which ARCTIC's <object>_<action>_NN "
          "file names cannot hold; import it again under another name");
    const int64_t T = seq.n_frames();
    const Upsample up(T);
    auto origin = seq.origin.defined() ? seq.origin.to(torch::kFloat) : torch::zeros({3});
    auto angle = up.linear(seq.object_articulation().contiguous());
    auto R = torch::matmul(E, up.rotation(seq.object_rotation().unsqueeze(1)).squeeze(1));
    auto t = torch::matmul(up.linear(seq.object_translation().contiguous() + origin), E.transpose(0, 1));
    const bool moves_top = object->articulated() && (seq.object_articulation().max() - seq.object_articulation().min()).item<float>() > 0.1f;
    const std::string action = moves_top ? "use" : "grab";
    char num[16];
    std::snprintf(num, sizeof num, "%02d", ++counters[seq.object + "_" + action]);
    const std::string name = seq.object + "_" + action + "_" + num;
    auto dict = io::PyValue::dict();
    for (Side s : {Side::kRight, Side::kLeft}) {
      HandTrack h;
      h.rotations = up.rotation(seq.hand_rotations(s).contiguous());
      h.rotations.select(1, 0).copy_(torch::matmul(E, h.rotations.select(1, 0)));
      h.wrist = torch::matmul(up.linear(seq.hand_translation(s).contiguous() + origin), E.transpose(0, 1));
      const auto p = mano_from_hand(h, s, mano, /*subtract_hands_mean=*/true, torch::zeros({10}));
      auto hd = io::PyValue::dict();
      hd.set("rot", io::PyValue::array(p.rot));
      hd.set("pose", io::PyValue::array(p.pose));
      hd.set("trans", io::PyValue::array(p.trans));
      hd.set("shape", io::PyValue::array(p.shape));
      hd.set("fitting_err", io::PyValue::array(torch::zeros({p.rot.size(0)})));
      dict.set(s == Side::kLeft ? "left" : "right", hd);
    }
    io::save_npy_object((seqs / (name + ".mano.npy")).string(), dict);
    auto track = torch::cat({angle.unsqueeze(1), geo::matrix_to_axis_angle(R), t * 1000.0}, 1);
    io::save_npy((seqs / (name + ".object.npy")).string(), track.contiguous());
    if (written_objects.insert(seq.object).second) {
      const fs::path dir = root / "meta" / "object_vtemplates" / seq.object;
      fs::create_directories(dir);
      const auto& parts = object->parts();
      if (object->articulated()) {
        write_obj(dir / "bottom.obj", parts[static_cast<size_t>(object->part_index("bottom"))].mesh, 1000.f);
        write_obj(dir / "top.obj", parts[static_cast<size_t>(object->part_index("top"))].mesh, 1000.f);
      } else {
        write_obj(dir / "mesh.obj", parts.front().mesh, 1000.f);
      }
    }
    const std::string key = o.subject + "/" + name;
    split_lists[info.split == "val" || info.split == "test" ? info.split : "train"].push_back(key);
    report.names.emplace_back(info.id, key);
    progress.advance(1, key);
  }
  progress.finish();
  write_file_atomic((root / "splits_json" / "protocol_hoigpt.json").string(), split_lists.dump(2) + "\n");
  return report;
}

}  // namespace hoi::importers

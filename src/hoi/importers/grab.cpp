#include "hoi/importers/grab.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cmath>
#include <filesystem>
#include <map>
#include <set>

#include "hoi/core/error.h"
#include "hoi/core/progress.h"
#include "hoi/data/dataset.h"
#include "hoi/geometry/rotation.h"
#include "hoi/hand/mano_hand.h"
#include "hoi/importers/common.h"
#include "hoi/importers/mano_params.h"
#include "hoi/importers/world_frame.h"
#include "hoi/io/npy.h"
#include "hoi/io/npz.h"
#include "hoi/io/pickle.h"

namespace hoi::importers {

namespace fs = std::filesystem;
namespace geo = hoi::geometry;

namespace {

struct GrabFile {
  std::string subject, name;  // "s1", "mug_pass_1"
  fs::path path;
};

fs::path find_root(const std::string& root) {
  std::error_code ec;
  for (const fs::path& p : {fs::path(root), fs::path(root) / "GRAB"})
    if (fs::is_directory(p / "grab", ec)) return p;
  throw Error("data import grab: '" + root + "' holds no grab/ folder (nor GRAB/grab/); give --root the folder that "
              "GRAB's unzip_grab.py extracted into, with grab/sN/*.npz and tools/object_meshes/");
}

std::vector<GrabFile> list_sequences(const fs::path& root, const std::vector<std::string>& subjects) {
  std::vector<fs::path> dirs;
  for (const auto& e : fs::directory_iterator(root / "grab"))
    if (e.is_directory()) dirs.push_back(e.path());
  std::sort(dirs.begin(), dirs.end());
  std::set<std::string> wanted(subjects.begin(), subjects.end()), found;
  std::vector<GrabFile> out;
  for (const auto& dir : dirs) {
    const std::string subject = dir.filename().string();
    if (!wanted.empty() && !wanted.count(subject)) continue;
    found.insert(subject);
    std::vector<fs::path> files;
    for (const auto& e : fs::directory_iterator(dir))
      if (e.is_regular_file() && e.path().extension() == ".npz") files.push_back(e.path());
    std::sort(files.begin(), files.end());
    for (const auto& f : files) out.push_back({subject, f.stem().string(), f});
  }
  for (const auto& s : wanted)
    check(found.count(s), "data import grab: no subject folder grab/" + s + " under '" + root.string() + "'");
  return out;
}

// "lift" -> "lifts", "pass" -> "passes", "fly" -> "flies".
std::string third_person(const std::string& v) {
  static const std::map<std::string, std::string> irregular = {{"have", "has"}, {"do", "does"}, {"go", "goes"}};
  if (auto it = irregular.find(v); it != irregular.end()) return it->second;
  auto ends = [&](const std::string& s) { return v.size() >= s.size() && v.compare(v.size() - s.size(), s.size(), s) == 0; };
  if (ends("s") || ends("sh") || ends("ch") || ends("x") || ends("z")) return v + "es";
  if (v.size() > 1 && v.back() == 'y' && std::string("aeiou").find(v[v.size() - 2]) == std::string::npos)
    return v.substr(0, v.size() - 1) + "ies";
  return v + "s";
}

// "{who} {lift} the {o}." with the subject, the object and verbs agreeing with the subject.
std::string fill(const std::string& t, const CaptionSubject& who, const std::string& object) {
  std::string out;
  for (size_t i = 0; i < t.size(); ++i) {
    if (t[i] != '{') {
      out += t[i];
      continue;
    }
    const size_t j = t.find('}', i);
    const std::string key = t.substr(i + 1, j - i - 1);
    out += key == "who" ? who.who : key == "o" ? object : who.one ? third_person(key) : key;
    i = j;
  }
  return out;
}

// torch [T, n] float from a dict entry; names the path and the expected shape when wrong.
torch::Tensor array_of(const io::PyValue& d, const std::string& key, int64_t T, int64_t n) {
  const auto* v = d.find(key);
  check(v != nullptr && v->is_array(), d.path() + ": no '" + key + "' array");
  auto t = v->tensor().to(torch::kFloat);
  check(t.dim() == 2 && t.size(0) == T && (n < 0 || t.size(1) == n),
        v->path() + " has shape " + c10::str(t.sizes()) + ", expected [" + std::to_string(T) + ", " +
            (n < 0 ? std::string("K") : std::to_string(n)) + "]");
  check(t.isfinite().all().item<bool>(), v->path() + " holds NaN or infinite values");
  return t.contiguous();
}

const io::PyValue& dict_of(const io::NpzFile& npz, const std::string& member, const std::string& source) {
  const auto& v = npz.at(member);
  check(v.is_dict(), source + ": '" + member + "' is not a dict (GRAB stores it as a 0-d object array holding one)");
  return v;
}

// The MANO betas GRAB fitted to a subject's hand template: the template path `vtemp`
// ("tools/subject_meshes/male/s1_rhand.ply") with _betas.npy for .ply. Zeros (the mean shape) and
// a warning when the hand names no template or the file is missing.
torch::Tensor subject_betas(const fs::path& root, const io::PyValue& hand, const std::string& source,
                            std::vector<std::string>& warnings) {
  const auto* vtemp = hand.find("vtemp");
  if (vtemp == nullptr || vtemp->kind() != io::PyValue::Kind::Str) {
    warnings.push_back(source + ": " + hand.path() + " names no 'vtemp' template; the wrist uses MANO's mean shape");
    return torch::zeros({10});
  }
  fs::path path = root / vtemp->as_str();
  path.replace_extension();
  path += "_betas.npy";
  std::error_code ec;
  if (!fs::exists(path, ec)) {
    warnings.push_back("'" + path.string() + "' is missing (unzip GRAB's tools/subject_meshes/); the wrist uses " +
                       "MANO's mean shape");
    return torch::zeros({10});
  }
  auto betas = io::load_npy_tensor(path.string()).to(torch::kFloat).flatten();
  check(betas.numel() == 10, "'" + path.string() + "' holds " + std::to_string(betas.numel()) +
                                 " values, expected MANO's 10 betas");
  check(betas.isfinite().all().item<bool>(), "'" + path.string() + "' holds NaN or infinite values");
  return betas.contiguous();
}

}  // namespace

std::vector<std::string> grab_captions(const std::string& intent, const std::string& object, bool left, bool right) {
  static const std::map<std::string, std::vector<std::string>> phrases = {
      {"lift",
       {"{who} {lift} the {o} off the table and {put} it back down.",
        "{who} {pick} up the {o}, {hold} it up and {set} it down again.",
        "{who} {raise} the {o} and {lower} it back onto the table."}},
      {"pass",
       {"{who} {pick} up the {o} and {hand} it over to someone.", "{who} {pass} the {o} across the table.",
        "{who} {lift} the {o} and {offer} it to another person."}},
      {"offhand",
       {"{who} {move} the {o} from one hand to the other.", "{who} {pick} up the {o} and {pass} it to the other hand.",
        "{who} {swap} the {o} between the hands."}},
      {"inspect",
       {"{who} {pick} up the {o} and {look} it over.", "{who} {turn} the {o} around to inspect it.",
        "{who} {lift} the {o} and {examine} it from all sides."}},
      {"drink",
       {"{who} {lift} the {o} to the mouth and {drink} from it.", "{who} {drink} from the {o}.",
        "{who} {pick} up the {o}, {take} a sip and {put} it back."}},
      {"eat",
       {"{who} {bring} the {o} to the mouth and {take} a bite.", "{who} {pick} up the {o} and {eat} from it.",
        "{who} {lift} the {o} to take a bite of it."}},
      {"pour",
       {"{who} {tilt} the {o} to pour from it.", "{who} {pick} up the {o} and {pour} from it.",
        "{who} {lift} the {o} and {tip} it over to pour."}},
      {"see",
       {"{who} {look} through the {o}.", "{who} {hold} the {o} up to the eyes.",
        "{who} {pick} up the {o} and {look} through it."}},
      {"takepicture",
       {"{who} {take} a picture with the {o}.", "{who} {hold} up the {o} to take a photo.",
        "{who} {pick} up the {o} and {snap} a picture."}},
      {"use",
       {"{who} {use} the {o}.", "{who} {pick} up the {o} and {use} it.", "{who} {work} with the {o}."}},
      {"play",
       {"{who} {play} the {o}.", "{who} {pick} up the {o} and {play} it.", "{who} {hold} the {o} up to play it."}},
      {"call",
       {"{who} {hold} the {o} to the ear for a call.", "{who} {pick} up the {o} to make a call.",
        "{who} {lift} the {o} and {talk} into it."}},
      {"brush",
       {"{who} {brush} the teeth with the {o}.", "{who} {pick} up the {o} and {brush} with it.",
        "{who} {move} the {o} back and forth at the mouth."}},
      {"toast",
       {"{who} {raise} the {o} for a toast.", "{who} {lift} the {o} and {clink} it in a toast.",
        "{who} {hold} up the {o} to toast."}},
      {"fly",
       {"{who} {fly} the {o} through the air.", "{who} {pick} up the {o} and {swoop} it around.",
        "{who} {move} the {o} through the air like it flies."}}};
  const auto who = CaptionSubject::of(left, right);
  const std::string o = display_name(object);
  std::vector<std::string> out;
  if (auto it = phrases.find(intent); it != phrases.end()) {
    for (const auto& t : it->second) out.push_back(fill(t, who, o));
  } else {
    for (const std::string& t : {"{who} {use} the {o} to " + intent + ".", "{who} {pick} up the {o} and " + intent + ".",
                                "{who} {handle} the {o} (" + intent + ")."})
      out.push_back(fill(t, who, o));
  }
  return out;
}

ImportReport import_grab(const GrabImportOptions& o, std::ostream& log) {
  check_new_dataset(o.out, "data import grab");
  const fs::path root = find_root(o.root);
  auto files = list_sequences(root, o.subjects);
  check(!files.empty(), "data import grab: no *.npz under '" + (root / "grab").string() + "'");
  if (o.max_sequences > 0 && static_cast<int64_t>(files.size()) > o.max_sequences) files.resize(o.max_sequences);
  const auto splits = SplitFile::read(o.split_file);
  ImportReport report;
  const auto mano = ManoConversion::load(o.mano_dir);

  // First pass: each file's object track, for the up axis.
  struct Loaded {
    io::NpzFile npz;
    std::string object, intent;
    double fps = 120;
    int64_t T = 0;
    torch::Tensor R, t;  // the mesh file's pose, column vectors
  };
  std::vector<Loaded> seqs;
  std::vector<torch::Tensor> positions;
  for (const auto& f : files) {
    Loaded l;
    const auto source = "'" + f.path.string() + "'";
    l.npz = io::load_npz(f.path.string());
    l.object = l.npz.at("obj_name").as_str();
    l.intent = l.npz.at("motion_intent").as_str();
    l.fps = l.npz.at("framerate").as_float();
    check(l.fps > 0, source + ": framerate must be positive");
    const auto& params = dict_of(l.npz, "object", source).at("params");
    l.T = params.at("transl").tensor().size(0);
    check(l.T > 1, source + ": the object has fewer than 2 frames");
    auto aa = array_of(params, "global_orient", l.T, 3);
    l.R = geo::axis_angle_to_matrix(aa).transpose(-1, -2).contiguous();  // GRAB: x R(aa) on rows
    l.t = array_of(params, "transl", l.T, 3);
    positions.push_back(l.t);
    seqs.push_back(std::move(l));
  }
  report.up = choose_up_axis(o.up, positions, "data import grab", log);
  const torch::Tensor W = up_rotation(report.up, "--up");
  if (!mano.exact())
    report.warnings.push_back("no --mano: wrists use MANO's mean-shape J_0, not J_0 of each subject's fitted hand "
                              "shape (a few mm); the finger poses come from GRAB's fullpose as given");

  std::map<std::string, ReleaseObject> objects;
  for (const auto& l : seqs) {
    if (objects.count(l.object)) continue;
    objects::ImportOptions io;
    io.name = "grab_" + l.object;
    const fs::path mesh = root / "tools" / "object_meshes" / "contact_meshes" / (l.object + ".ply");
    check(fs::exists(mesh), "'" + mesh.string() + "' is missing; unzip GRAB's object meshes (tools/object_meshes/)");
    io.mesh = mesh.string();
    io.up = upward_axis(torch::matmul(W, l.R[0]));
    io.description = "GRAB's " + display_name(l.object) + " (tools/object_meshes/contact_meshes/" + l.object + ".ply)";
    io.display = display_name(l.object);
    objects.emplace(l.object, import_release_object(io, o.out, report.warnings));
    report.objects.push_back(io.name);
  }

  const auto contact_hands = ContactHands::load(o.mano_dir);
  data::DatasetWriter writer(o.out);
  Progress progress("data import grab", static_cast<int64_t>(files.size()), "sequences", &log);
  for (size_t i = 0; i < files.size(); ++i) {
    const auto& f = files[i];
    const auto& l = seqs[i];
    const auto source = "'" + f.path.string() + "'";
    CapturedSequence c;
    c.fps = l.fps;
    c.angle = torch::zeros({l.T});
    c.R = l.R;
    c.t = l.t;
    for (Side s : {Side::kLeft, Side::kRight}) {
      const int k = s == Side::kLeft ? 0 : 1;
      const auto& hand = dict_of(l.npz, k == 0 ? "lhand" : "rhand", source);
      const auto& params = hand.at("params");
      ManoParams p;
      p.rot = array_of(params, "global_orient", l.T, 3);
      p.trans = array_of(params, "transl", l.T, 3);
      // Only J_0 depends on the shape; without MANO it is the mean shape's whatever the betas.
      p.shape = mano.exact() ? subject_betas(root, hand, source, report.warnings) : torch::zeros({10});
      if (params.find("fullpose")) {
        auto full = array_of(params, "fullpose", l.T, -1);
        check(full.size(1) == 45 || full.size(1) == 48,
              params.at("fullpose").path() + " has " + std::to_string(full.size(1)) + " values per frame, expected 45");
        p.pose = full.size(1) == 48 ? full.narrow(1, 3, 45).contiguous() : full;
      } else {
        check(mano.exact(), source + ": the hands hold PCA coefficients only (no 'fullpose'); pass --mano DIR "
                                          "so that MANO's hands_components turn them into joint rotations");
        auto coeff = array_of(params, "hand_pose", l.T, -1);
        p.pose = mano.model(s)->pca_to_axis_angle(coeff, /*add_mean=*/false).reshape({l.T, 45});
      }
      c.hands[k] = hand_from_mano(p, s, mano, /*add_hands_mean=*/false, params.path());
    }
    const auto seq = place_in_world(c, W, objects.at(l.object), source);
    const auto contact = measure_contact(seq, *objects.at(l.object).object, contact_hands);
    const auto info = release_info("grab", f.subject, f.name, splits.split(f.subject, f.name), l.intent,
                                   grab_captions(l.intent, l.object, contact[0], contact[1]), contact, seq.n_frames());
    writer.add(info, seq);
    ++report.splits[info.split];
    progress.advance(1, f.subject + "/" + f.name);
  }
  progress.finish();
  writer.finish();
  report.sequences = static_cast<int64_t>(files.size());
  return report;
}

}  // namespace hoi::importers

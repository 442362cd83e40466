// Dataset folder reading, validation and writing.
#include "hoi/data/dataset.h"

#include <filesystem>
#include <fstream>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/data/json_lines.h"
#include "hoi/io/safetensors.h"

namespace hoi::data {
namespace fs = std::filesystem;

namespace {

const std::set<std::string> kSplits = {"train", "val", "test"};
const std::set<std::string> kKnownFields = {"id",  "split",    "object",  "n_frames",
                                            "fps", "captions", "actions", "contact"};

bool valid_id(const std::string& id) {
  if (id.empty() || id.size() > 200) return false;
  for (char c : id)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.')) return false;
  return id != "." && id != "..";
}

}  // namespace

nlohmann::json to_json(const SequenceInfo& info) {
  nlohmann::json j = nlohmann::json::object();
  j["id"] = info.id;
  j["split"] = info.split;
  j["object"] = info.object;
  j["n_frames"] = info.n_frames;
  j["fps"] = info.fps;
  j["captions"] = info.captions;
  nlohmann::json actions = nlohmann::json::array();
  for (const auto& a : info.actions)
    actions.push_back({{"name", a.name}, {"hands", a.hands}, {"start", a.start}, {"end", a.end}});
  j["actions"] = actions;
  j["contact"] = {{"left", info.contact_left}, {"right", info.contact_right}};
  for (auto it = info.extra.begin(); it != info.extra.end(); ++it) j[it.key()] = it.value();
  return j;
}

SequenceInfo sequence_info_from_json(const nlohmann::json& j, const std::string& where) {
  auto fail = [&](const std::string& what) { throw Error(where + ": " + what); };
  if (!j.is_object()) fail("a manifest line must be a JSON object");
  auto need = [&](const char* key) -> const nlohmann::json& {
    if (!j.contains(key)) fail(std::string("field '") + key + "' is missing");
    return j.at(key);
  };
  SequenceInfo s;
  if (!need("id").is_string() || !valid_id(j["id"].get<std::string>()))
    fail("field 'id' must be a non-empty string of letters, digits, '_', '-', '.'");
  s.id = j["id"];
  if (!need("split").is_string() || !kSplits.count(j["split"].get<std::string>()))
    fail("field 'split' must be one of train, val, test");
  s.split = j["split"];
  if (!need("object").is_string() || j["object"].get<std::string>().empty()) fail("field 'object' must be a name");
  s.object = j["object"];
  if (!need("n_frames").is_number_integer() || j["n_frames"].get<int64_t>() < 1)
    fail("field 'n_frames' must be a positive integer");
  s.n_frames = j["n_frames"];
  if (!need("fps").is_number() || !(j["fps"].get<double>() > 0)) fail("field 'fps' must be a positive number");
  s.fps = j["fps"];
  const auto& caps = need("captions");
  if (!caps.is_array()) fail("field 'captions' must be an array of strings");
  for (const auto& c : caps) {
    if (!c.is_string() || c.get<std::string>().empty()) fail("field 'captions' holds an empty or non-string entry");
    s.captions.push_back(c);
  }
  const auto& acts = need("actions");
  if (!acts.is_array()) fail("field 'actions' must be an array");
  for (size_t i = 0; i < acts.size(); ++i) {
    const auto& a = acts[i];
    std::string at = "actions[" + std::to_string(i) + "]";
    if (!a.is_object() || !a.contains("name") || !a["name"].is_string() || !a.contains("start") ||
        !a["start"].is_number_integer() || !a.contains("end") || !a["end"].is_number_integer())
      fail(at + " needs name (string), start and end (integers)");
    ActionSpan span{a["name"], {}, a["start"], a["end"]};
    if (span.start < 0 || span.end <= span.start || span.end > s.n_frames)
      fail(at + " spans frames [" + std::to_string(span.start) + ", " + std::to_string(span.end) +
           ") outside the sequence's " + std::to_string(s.n_frames) + " frames");
    if (a.contains("hands")) {
      if (!a["hands"].is_array()) fail(at + ".hands must be an array");
      for (const auto& h : a["hands"]) {
        if (!h.is_string() || (h != "left" && h != "right")) fail(at + ".hands entries must be 'left' or 'right'");
        span.hands.push_back(h);
      }
    }
    s.actions.push_back(span);
  }
  const auto& contact = need("contact");
  if (!contact.is_object() || !contact.contains("left") || !contact["left"].is_boolean() ||
      !contact.contains("right") || !contact["right"].is_boolean())
    fail("field 'contact' must be {\"left\": bool, \"right\": bool}");
  s.contact_left = contact["left"];
  s.contact_right = contact["right"];
  for (auto it = j.begin(); it != j.end(); ++it)
    if (!kKnownFields.count(it.key())) s.extra[it.key()] = it.value();
  return s;
}

std::vector<JsonLine> read_json_lines(const std::string& path, const std::string& fix) {
  std::istringstream in(hoi::read_file(path));
  std::vector<JsonLine> out;
  std::string line;
  for (size_t line_no = 1; std::getline(in, line); ++line_no) {
    if (line.find_first_not_of(" \t\r") == std::string::npos) continue;
    const std::string where = path + ":" + std::to_string(line_no);
    // A line nested thousands deep parses, but copying it recurses that deep; none of ours nests past 4.
    constexpr int kMaxDepth = 32;
    bool too_deep = false;
    auto depth_limit = [&](int depth, nlohmann::json::parse_event_t, nlohmann::json&) {
      if (depth > kMaxDepth) too_deep = true;
      return !too_deep;
    };
    try {
      auto j = nlohmann::json::parse(line, depth_limit);
      if (too_deep) throw Error(where + ": the JSON nests deeper than " + std::to_string(kMaxDepth) + " levels" + fix);
      out.push_back({where, std::move(j)});
    } catch (const nlohmann::json::exception& e) {
      throw Error(where + ": not valid JSON (" + e.what() + ")" + fix);
    }
  }
  return out;
}

std::vector<InfoLine> read_info_lines(const std::string& path, const std::vector<std::string>& drop,
                                      const std::string& fix) {
  std::vector<InfoLine> out;
  for (auto& [where, j] : read_json_lines(path, fix)) {
    for (const auto& k : drop)
      if (j.is_object()) j.erase(k);
    out.push_back({where, sequence_info_from_json(j, where)});
  }
  return out;
}

Dataset Dataset::open(const std::string& dir, const std::set<std::string>& known_objects) {
  Dataset d;
  d.dir_ = dir;
  const std::string manifest = (fs::path(dir) / "manifest.jsonl").string();
  if (!fs::is_directory(dir)) throw Error("dataset folder '" + dir + "' does not exist");
  if (!fs::exists(manifest))
    throw Error("'" + manifest +
                "' not found: a dataset folder needs manifest.jsonl (make one with `hoigpt data synth`)");
  std::set<std::string> objects = known_objects;
  for (const auto& o : d.stored_objects()) objects.insert(o);
  for (auto& [where, info] : read_info_lines(manifest)) {
    if (d.index_.count(info.id)) throw Error(where + ": id '" + info.id + "' appears twice");
    if (!objects.count(info.object)) {
      std::string names;
      for (const auto& o : objects) names += (names.empty() ? "" : ", ") + o;
      throw Error(where + ": unknown object '" + info.object + "' (known: " + (names.empty() ? "none" : names) +
                  "); add it to objects/ or use a library object");
    }
    d.index_[info.id] = d.sequences_.size();
    d.sequences_.push_back(std::move(info));
  }
  return d;
}

std::vector<SequenceInfo> Dataset::split(const std::string& name) const {
  std::vector<SequenceInfo> out;
  for (const auto& s : sequences_)
    if (s.split == name) out.push_back(s);
  return out;
}

const SequenceInfo& Dataset::info(const std::string& id) const {
  auto it = index_.find(id);
  if (it == index_.end()) throw Error("dataset '" + dir_ + "' has no sequence '" + id + "' (see manifest.jsonl)");
  return sequences_[it->second];
}

HoiSequence Dataset::load(const std::string& id) const {
  const SequenceInfo& meta = info(id);
  const std::string path = (fs::path(dir_) / "seq" / (id + ".safetensors")).string();
  if (!fs::exists(path)) throw Error("'" + path + "' is missing, but manifest.jsonl lists sequence '" + id + "'");
  HoiSequence s = load_sequence(path);
  if (s.n_frames() != meta.n_frames)
    throw Error("'" + path + "' has " + std::to_string(s.n_frames()) + " frames but manifest.jsonl says " +
                std::to_string(meta.n_frames) + ": regenerate the dataset or fix the manifest");
  if (s.object != meta.object)
    throw Error("'" + path + "' is of object '" + s.object + "' but manifest.jsonl says '" + meta.object + "'");
  if (std::abs(s.fps - meta.fps) > 1e-6)
    throw Error("'" + path + "' has fps " + std::to_string(s.fps) + " but manifest.jsonl says " +
                std::to_string(meta.fps));
  return s;
}

size_t Dataset::validate_all() const {
  for (const auto& s : sequences_) load(s.id);
  return sequences_.size();
}

std::set<std::string> Dataset::stored_objects() const {
  std::set<std::string> out;
  fs::path objdir = fs::path(dir_) / "objects";
  if (!fs::is_directory(objdir)) return out;
  for (const auto& e : fs::directory_iterator(objdir))
    if (e.path().extension() == ".safetensors") out.insert(e.path().stem().string());
  return out;
}

DatasetWriter::DatasetWriter(const std::string& dir) : dir_(dir) {
  // An empty path would write the manifest and seq/ into the working folder.
  if (dir.empty()) throw Error("the dataset folder to write is empty; give a folder path (--out DIR)");
  std::error_code ec;
  fs::create_directories(fs::path(dir) / "seq", ec);
  if (ec) throw Error("cannot create dataset folder '" + dir + "': " + ec.message());
}

void DatasetWriter::add(SequenceInfo info, const HoiSequence& seq, int64_t position) {
  if (!valid_id(info.id)) throw Error("DatasetWriter: invalid sequence id '" + info.id + "'");
  info.n_frames = seq.n_frames();
  info.fps = seq.fps;
  info.object = seq.object;
  sequence_info_from_json(to_json(info), "sequence '" + info.id + "'");  // same checks as reading
  {
    std::lock_guard<std::mutex> lock(mu_);
    if (ids_.count(info.id)) throw Error("DatasetWriter: sequence id '" + info.id + "' added twice");
    if (position < 0) position = infos_.empty() ? 0 : infos_.rbegin()->first + 1;
    if (infos_.count(position))
      throw Error("DatasetWriter: position " + std::to_string(position) + " given to two sequences");
    ids_.insert(info.id);
  }
  save_sequence((fs::path(dir_) / "seq" / (info.id + ".safetensors")).string(), seq, info.id);
  std::lock_guard<std::mutex> lock(mu_);
  infos_.emplace(position, std::move(info));
}

void DatasetWriter::add_object(const std::string& name, const std::map<std::string, torch::Tensor>& tensors,
                               const std::map<std::string, std::string>& metadata) {
  if (!valid_id(name)) throw Error("DatasetWriter: invalid object name '" + name + "'");
  io::save_safetensors((fs::path(dir_) / "objects" / (name + ".safetensors")).string(), tensors, metadata);
}

void DatasetWriter::finish() {
  std::ostringstream out;
  std::lock_guard<std::mutex> lock(mu_);
  for (const auto& [position, info] : infos_) out << to_json(info).dump() << "\n";
  hoi::write_file_atomic((fs::path(dir_) / "manifest.jsonl").string(), out.str());
}

}  // namespace hoi::data

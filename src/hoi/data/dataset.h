// A dataset folder (DESIGN §5): manifest.jsonl (one JSON line per sequence), seq/<id>.safetensors
// and objects/ (the meshes and point clouds its sequences use). Reading validates every line and,
// on load, each sequence against its line, so bad data is reported with file, line and field.
#pragma once
#include <nlohmann/json.hpp>

#include <map>
#include <mutex>
#include <set>
#include <string>
#include <vector>

#include "hoi/data/hoi_sequence.h"

namespace hoi::data {

struct ActionSpan {
  std::string name;                // e.g. "grasp", "lift", "open"
  std::vector<std::string> hands;  // subset of {"left", "right"}
  int64_t start = 0;               // first frame (inclusive)
  int64_t end = 0;                 // last frame (exclusive)
};

struct SequenceInfo {
  std::string id;
  std::string split;  // "train" | "val" | "test"
  std::string object;
  int64_t n_frames = 0;
  double fps = 20.0;
  std::vector<std::string> captions;
  std::vector<ActionSpan> actions;
  bool contact_left = false;  // measured hand-object contact anywhere in the clip
  bool contact_right = false;
  nlohmann::json extra = nlohmann::json::object();  // any further fields, kept on rewrite
};

nlohmann::json to_json(const SequenceInfo& info);
// Parses and validates one manifest line; `where` (e.g. "DIR/manifest.jsonl:12") prefixes errors.
SequenceInfo sequence_info_from_json(const nlohmann::json& j, const std::string& where);

// One line of a JSON-lines file of sequence infos, and where it is ("PATH:LINE") for messages.
struct InfoLine {
  std::string where;
  SequenceInfo info;
};

// Every line of a JSON-lines file of sequence infos (a manifest, a token corpus's lines), blank
// lines skipped, keys in `drop` removed before parsing (a corpus's own fields). Errors name the
// file and line; `fix` is appended to them (e.g. "; rebuild the corpus").
std::vector<InfoLine> read_info_lines(const std::string& path, const std::vector<std::string>& drop = {},
                                      const std::string& fix = "");

class Dataset {
 public:
  // Reads DIR/manifest.jsonl. `known_objects` (e.g. the object library's names) widens the set
  // of valid object names beyond those stored in DIR/objects/.
  static Dataset open(const std::string& dir, const std::set<std::string>& known_objects = {});

  const std::string& dir() const { return dir_; }
  const std::vector<SequenceInfo>& sequences() const { return sequences_; }
  std::vector<SequenceInfo> split(const std::string& name) const;
  const SequenceInfo& info(const std::string& id) const;  // throws for an unknown id
  // Loads seq/<id>.safetensors and checks it against the manifest (frame count, object, fps).
  HoiSequence load(const std::string& id) const;
  // Loads and checks every sequence; returns the number checked.
  size_t validate_all() const;
  // Objects stored in DIR/objects/ (<name>.safetensors).
  std::set<std::string> stored_objects() const;

 private:
  std::string dir_;
  std::vector<SequenceInfo> sequences_;
  std::map<std::string, size_t> index_;
};

// Writes a dataset folder: sequences as they come, the manifest (atomically) on finish().
class DatasetWriter {
 public:
  explicit DatasetWriter(const std::string& dir);
  // Writes seq/<info.id>.safetensors; fills n_frames, fps and object of `info` from `seq`.
  // Thread-safe. The manifest lists sequences by `position` (default: after those added so far),
  // so workers finishing in any order still give the same file.
  void add(SequenceInfo info, const HoiSequence& seq, int64_t position = -1);
  // Stores an object's arrays (e.g. points, normals, part meshes) as objects/<name>.safetensors.
  void add_object(const std::string& name, const std::map<std::string, torch::Tensor>& tensors,
                  const std::map<std::string, std::string>& metadata = {});
  // Writes manifest.jsonl atomically, in the order sequences were added.
  void finish();
  size_t size() const { return infos_.size(); }

 private:
  std::string dir_;
  std::map<int64_t, SequenceInfo> infos_;
  std::set<std::string> ids_;
  std::mutex mu_;
};

}  // namespace hoi::data

#include "fuzz/readers.h"

#include <torch/torch.h>
#include <unistd.h>

#include <filesystem>
#include <fstream>
#include <stdexcept>
#include <utility>
#include <vector>

#include "hoi/core/error.h"
#include "hoi/core/hoi_tokens.h"
#include "hoi/data/dataset.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/eval/evaluator.h"
#include "hoi/eval/protocol.h"
#include "hoi/geometry/mesh_file.h"
#include "hoi/hand/mano_convert.h"
#include "hoi/hand/webxr_hand.h"
#include "hoi/io/npy.h"
#include "hoi/io/npz.h"
#include "hoi/io/pickle.h"
#include "hoi/io/safetensors.h"
#include "hoi/lm/hf_checkpoint.h"
#include "hoi/lm/sentencepiece_model.h"
#include "hoi/objects/mesh_json.h"
#include "hoi/objects/user_objects.h"
#include "hoi/tasks/corpus.h"
#include "hoi/tasks/templates.h"
#include "hoi/tokenizer/corpus.h"
#include "hoi/tokenizer/tokenizer.h"

namespace fs = std::filesystem;

namespace hoi::fuzz {
namespace {

// One scratch folder per process, removed at exit; path readers get their bytes written there.
class Scratch {
 public:
  Scratch() {
    dir_ = fs::temp_directory_path() / ("hoigpt-fuzz-" + std::to_string(::getpid()));
    fs::create_directories(dir_);
  }
  ~Scratch() {
    std::error_code ec;
    fs::remove_all(dir_, ec);
  }
  // Writes `bytes` as `name` in sub-folder `folder` (made when missing) and returns its path.
  std::string put(const std::string& folder, const std::string& name, const std::string& bytes) {
    const auto sub = dir_ / folder;
    fs::create_directories(sub);
    const auto path = sub / name;
    std::ofstream(path, std::ios::binary | std::ios::trunc)
        .write(bytes.data(), static_cast<std::streamsize>(bytes.size()));
    return path.string();
  }
  // Sub-folder `folder`, emptied, holding `files` (name, bytes); returns its path.
  std::string folder(const std::string& folder, const std::vector<std::pair<std::string, std::string>>& files) {
    const auto sub = dir_ / folder;
    std::error_code ec;
    fs::remove_all(sub, ec);
    for (const auto& [name, bytes] : files) put(folder, name, bytes);
    fs::create_directories(sub);
    return sub.string();
  }

 private:
  fs::path dir_;
};

Scratch& scratch() {
  static Scratch s;
  return s;
}

// A failure of a property the reader promises (not a rejected input): reported as a defect.
void expect(bool cond, const std::string& what) {
  if (!cond) throw std::logic_error("fuzz: " + what);
}

void read_safetensors(const std::string& b) { io::parse_safetensors(b, "fuzz input"); }

void read_sequence(const std::string& b) {
  const auto seq = data::load_sequence(scratch().put("sequence", "s.safetensors", b));
  expect(seq.frames.dim() == 2 && seq.frames.size(0) > 0, "load_sequence returned an empty sequence");
}

void read_manifest(const std::string& b) { data::read_info_lines(scratch().put("manifest", "manifest.jsonl", b)); }

void read_token_corpus(const std::string& b) {
  const auto parts = split_parts(b, 2);
  tokenizer::load_corpus(
      scratch().folder("token_corpus", {{"tokens.safetensors", parts[0]}, {"tokens.jsonl", parts[1]}}));
}

void read_task_corpus(const std::string& b) {
  const auto parts = split_parts(b, 2);
  tasks::load_task_corpus(scratch().folder("task_corpus", {{"test.safetensors", parts[0]}, {"test.jsonl", parts[1]}}),
                          "test");
}

// A config.json beside an empty model.safetensors (the loaders check that both exist).
void read_tokenizer_config(const std::string& b) {
  tokenizer::load_config(scratch().folder("tokenizer_config", {{"config.json", b}, {"model.safetensors", ""}}));
}

void read_evaluator_config(const std::string& b) {
  eval::load_evaluator_config(scratch().folder("evaluator_config", {{"config.json", b}, {"model.safetensors", ""}}));
}

void read_t5_config(const std::string& b) { lm::load_t5_config(scratch().folder("t5_config", {{"config.json", b}})); }

// A sharded checkpoint: the index, then one shard under the name a Hugging Face save gives it,
// beside a fixed tiny config.
void read_t5_index(const std::string& b) {
  const auto parts = split_parts(b, 2);
  const std::string config =
      R"({"d_model": 8, "d_ff": 16, "d_kv": 4, "num_heads": 2, "num_layers": 1, "num_decoder_layers": 1,
          "vocab_size": 16, "feed_forward_proj": "gated-gelu", "tie_word_embeddings": false})";
  lm::load_t5(scratch().folder("t5_index", {{"config.json", config},
                                            {"model.safetensors.index.json", parts[0]},
                                            {"model-00001-of-00001.safetensors", parts[1]}}));
}

void read_spiece(const std::string& b) {
  const auto model = lm::SentencePieceModel::from_bytes(b, "fuzz input");
  // A model that loads must encode text without failing.
  model.encode("pick up the mug");
}

void read_hand_gltf(const std::string& b) {
  hand::WebxrHandModel::load(scratch().put("hand_gltf", "hand.glb", b), Side::kRight);
}

// The text form: what parses must write back to the same ids.
void read_hoi_text(const std::string& b) {
  const auto ids = parse_hoi_text(b, 8192, 512);
  const auto again = parse_hoi_text(hoi_text(ids), 8192, 512);
  expect(torch::equal(ids, again), "hoi_text(parse_hoi_text(x)) does not parse back to the same ids");
}

void read_templates(const std::string& b) {
  const auto t = tasks::PromptTemplates::parse(b, "fuzz input");
  tasks::PromptTemplates::parse(t.to_json(), "fuzz input, written back");
}

void read_npy(const std::string& b) { io::parse_npy(b, "fuzz input"); }
void read_npz(const std::string& b) { io::parse_npz(b, "fuzz input"); }
void read_pickle(const std::string& b) { io::parse_pickle(b, "fuzz input"); }
void read_mano_pickle(const std::string& b) {
  hand::mano_arrays_from_pickle(scratch().put("mano", "MANO_RIGHT.pkl", b));
}

void read_mesh_obj(const std::string& b) { geometry::read_mesh_file(scratch().put("mesh", "mesh.obj", b)); }

void read_mesh_ply(const std::string& b) { geometry::read_mesh_file(scratch().put("mesh", "mesh.ply", b)); }

void read_mesh_json(const std::string& b) { objects::load_json_mesh(scratch().put("mesh_json", "mesh.json", b)); }

void read_object_file(const std::string& b) {
  objects::read_object_file(scratch().put("object", "mug.safetensors", b));
}

void read_generated_text(const std::string& b) {
  eval::load_generated_text(scratch().put("generated_text", "captions.jsonl", b));
}

}  // namespace

std::vector<std::string> split_parts(const std::string& bytes, int parts) {
  std::vector<std::string> out;
  const std::string sep = kPartSeparator;
  size_t at = 0;
  for (int i = 0; i + 1 < parts; ++i) {
    const auto end = bytes.find(sep, at);
    if (end == std::string::npos) {
      out.push_back(bytes.substr(std::min(at, bytes.size())));
      at = bytes.size();
      continue;
    }
    out.push_back(bytes.substr(at, end - at));
    at = end + sep.size();
  }
  out.push_back(at < bytes.size() ? bytes.substr(at) : std::string());
  return out;
}

const std::vector<Reader>& readers() {
  static const std::vector<Reader> list = {
      {"safetensors", "a .safetensors file", read_safetensors},
      {"sequence", "a dataset's seq/<id>.safetensors", read_sequence},
      {"manifest", "a manifest.jsonl", read_manifest},
      {"token_corpus", "a tokenizer corpus: tokens.safetensors, then tokens.jsonl", read_token_corpus},
      {"task_corpus", "an LM corpus split: <split>.safetensors, then <split>.jsonl", read_task_corpus},
      {"tokenizer_config", "a tokenizer folder's config.json", read_tokenizer_config},
      {"evaluator_config", "an evaluator folder's config.json", read_evaluator_config},
      {"t5_config", "a Hugging Face T5 config.json", read_t5_config},
      {"t5_index", "model.safetensors.index.json, then its one shard", read_t5_index},
      {"spiece", "a SentencePiece spiece.model", read_spiece},
      {"hand_gltf", "a WebXR hand .glb", read_hand_gltf},
      {"hoi_text", "the text form <hoi> … </hoi>", read_hoi_text},
      {"templates", "a prompt templates JSON file", read_templates},
      {"npy", "a NumPy .npy file", read_npy},
      {"npz", "a NumPy .npz archive", read_npz},
      {"pickle", "a Python pickle", read_pickle},
      {"mano_pickle", "MANO's MANO_RIGHT.pkl", read_mano_pickle},
      {"mesh_obj", "a Wavefront .obj mesh", read_mesh_obj},
      {"mesh_ply", "a .ply mesh (ASCII or binary)", read_mesh_ply},
      {"mesh_json", "an object library .json mesh", read_mesh_json},
      {"object_file", "a dataset's objects/<name>.safetensors", read_object_file},
      {"generated_text", "generated captions (JSON lines)", read_generated_text},
  };
  return list;
}

const Reader& reader(const std::string& name) {
  std::string names;
  for (const auto& r : readers()) {
    if (r.name == name) return r;
    names += (names.empty() ? "" : ", ") + r.name;
  }
  throw Error("fuzz: no reader '" + name + "'; the readers are " + names);
}

}  // namespace hoi::fuzz

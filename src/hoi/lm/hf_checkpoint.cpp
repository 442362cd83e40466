#include "hoi/lm/hf_checkpoint.h"

#include <torch/utils.h>
#include <nlohmann/json.hpp>

#include <cstdio>
#include <filesystem>
#include <iomanip>
#include <set>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/io/safetensors.h"

namespace hoi::lm {

namespace fs = std::filesystem;

T5Config load_t5_config(const std::string& dir) {
  const auto path = (fs::path(dir) / "config.json").string();
  check(fs::exists(path),
        "'" + dir + "' is not a T5 model folder: config.json is missing (create one with `hoigpt lm init`)");
  nlohmann::json j;
  try {
    j = nlohmann::json::parse(hoi::read_file(path));
  } catch (const nlohmann::json::exception& e) {
    throw Error(path + ": not valid JSON (" + e.what() + ")");
  }
  if (j.contains("model_type") && j["model_type"].is_string())
    check(j["model_type"] == "t5",
          path + ": model_type '" + j["model_type"].get<std::string>() + "' is not t5; only T5 / Flan-T5 folders load");
  return t5_config_from_hf_json(j, path);
}

namespace {

// name -> (tensor, file it came from)
std::map<std::string, std::pair<torch::Tensor, std::string>> read_weights(const std::string& dir) {
  std::map<std::string, std::pair<torch::Tensor, std::string>> out;
  auto take = [&](const std::string& file) {
    auto st = io::load_safetensors(file);
    for (auto& [name, t] : st.tensors) out[name] = {t, file};
  };
  const auto single = fs::path(dir) / "model.safetensors";
  const auto index = fs::path(dir) / "model.safetensors.index.json";
  if (fs::exists(single)) {
    take(single.string());
  } else if (fs::exists(index)) {
    nlohmann::json j;
    try {
      j = nlohmann::json::parse(hoi::read_file(index.string()));
    } catch (const nlohmann::json::exception& e) {
      throw Error(index.string() + ": not valid JSON (" + e.what() + ")");
    }
    check(j.contains("weight_map") && j["weight_map"].is_object(),
          index.string() + ": field 'weight_map' (tensor name -> shard file) is missing");
    std::set<std::string> files;
    for (auto& [name, file] : j["weight_map"].items()) {
      check(file.is_string(), index.string() + ": weight_map['" + name + "'] must be a file name");
      // A shard lies in the folder itself, as Hugging Face writes them: no path may lead elsewhere.
      const auto f = file.get<std::string>();
      check(!f.empty() && f.find('/') == std::string::npos && f.find('\\') == std::string::npos && f != "." &&
                f != "..",
            index.string() + ": weight_map['" + name + "'] names '" + f +
                "', not a file of the model folder (a shard's name holds no path)");
      files.insert(f);
    }
    for (const auto& f : files) {
      const auto p = fs::path(dir) / f;
      check(fs::exists(p), index.string() + " names shard '" + f + "', which is missing from " + dir);
      take(p.string());
    }
    for (auto& [name, file] : j["weight_map"].items())
      check(out.count(name) > 0,
            index.string() + ": tensor '" + name + "' is not in its shard " + file.get<std::string>());
  } else if (fs::exists(fs::path(dir) / "pytorch_model.bin")) {
    throw Error(dir +
                " holds pytorch_model.bin but no model.safetensors; convert it to safetensors first "
                "(e.g. save_pretrained(..., safe_serialization=True) in transformers)");
  } else {
    throw Error(dir + ": model.safetensors (or model.safetensors.index.json) is missing");
  }
  return out;
}

}  // namespace

T5Model load_t5(const std::string& dir, torch::Device device, torch::ScalarType dtype) {
  const auto config = load_t5_config(dir);
  T5Model model(config);
  auto weights = read_weights(dir);
  torch::NoGradGuard guard;
  std::set<std::string> used;
  for (auto& p : model->named_parameters()) {
    std::string name = p.key();
    auto it = weights.find(name);
    if (it == weights.end() && name == "shared.weight") {  // some exports keep only the stacks' copies
      it = weights.find("encoder.embed_tokens.weight");
      if (it == weights.end()) it = weights.find("decoder.embed_tokens.weight");
    }
    check(it != weights.end(),
          dir + ": tensor '" + name + "' is missing from the weights; the folder does not match its config.json");
    const auto& [t, file] = it->second;
    check(t.sizes() == p.value().sizes(), file + ": tensor '" + it->first + "' has shape " + c10::str(t.sizes()) +
                                              " but config.json implies " + c10::str(p.value().sizes()));
    check(t.is_floating_point(), file + ": tensor '" + it->first + "' is not floating point");
    p.value().copy_(t.to(torch::kFloat));
    used.insert(it->first);
  }
  for (auto& [name, entry] : weights) {
    if (used.count(name)) continue;
    const bool tied_copy = name == "encoder.embed_tokens.weight" || name == "decoder.embed_tokens.weight" ||
                           (name == "lm_head.weight" && config.tie_word_embeddings);
    check(tied_copy,
          entry.second + ": unexpected tensor '" + name + "' (not a parameter of the T5 config.json describes)");
  }
  model->to(device, dtype);
  model->eval();
  return model;
}

std::map<std::string, torch::Tensor> t5_state_dict(T5ModelImpl& model) {
  std::map<std::string, torch::Tensor> out;
  for (auto& p : model.named_parameters()) out[p.key()] = p.value().detach();
  return out;
}

void save_t5(T5ModelImpl& model, const std::string& dir, int64_t max_shard_bytes) {
  fs::create_directories(dir);
  auto config = to_hf_json(model.config());
  const auto dtype = model.shared->weight.scalar_type();
  config["torch_dtype"] = dtype == torch::kBFloat16 ? "bfloat16" : dtype == torch::kHalf ? "float16" : "float32";
  hoi::write_file_atomic((fs::path(dir) / "config.json").string(), config.dump(2) + "\n");

  auto tensors = t5_state_dict(model);
  const std::map<std::string, std::string> meta = {{"format", "pt"}};  // transformers requires it
  int64_t total = 0;
  for (auto& [n, t] : tensors) total += t.numel() * static_cast<int64_t>(t.element_size());
  const auto single = fs::path(dir) / "model.safetensors";
  const auto index = fs::path(dir) / "model.safetensors.index.json";
  if (max_shard_bytes <= 0 || total <= max_shard_bytes) {
    io::save_safetensors(single.string(), tensors, meta);
    if (fs::exists(index)) fs::remove(index);
    return;
  }
  std::vector<std::map<std::string, torch::Tensor>> shards(1);
  int64_t in_shard = 0;
  for (auto& [n, t] : tensors) {
    const int64_t bytes = t.numel() * static_cast<int64_t>(t.element_size());
    if (in_shard > 0 && in_shard + bytes > max_shard_bytes) {
      shards.emplace_back();
      in_shard = 0;
    }
    shards.back()[n] = t;
    in_shard += bytes;
  }
  nlohmann::json weight_map = nlohmann::json::object();
  for (size_t i = 0; i < shards.size(); ++i) {
    std::ostringstream name;
    name << "model-" << std::setw(5) << std::setfill('0') << i + 1 << "-of-" << std::setw(5) << std::setfill('0')
         << shards.size() << ".safetensors";
    io::save_safetensors((fs::path(dir) / name.str()).string(), shards[i], meta);
    for (auto& [n, t] : shards[i]) weight_map[n] = name.str();
  }
  nlohmann::json j = {{"metadata", {{"total_size", total}}}, {"weight_map", weight_map}};
  hoi::write_file_atomic(index.string(), j.dump(2) + "\n");
  if (fs::exists(single)) fs::remove(single);
}

}  // namespace hoi::lm

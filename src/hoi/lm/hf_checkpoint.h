// T5 folders in the Hugging Face layout: config.json (HF keys) and model.safetensors, or shards
// listed in model.safetensors.index.json. A downloaded google/flan-t5-base folder loads unchanged;
// a folder saved here loads in `transformers`.
#pragma once
#include <torch/types.h>

#include <map>
#include <string>

#include "hoi/lm/t5.h"

namespace hoi::lm {

T5Config load_t5_config(const std::string& dir);

// Builds the model from DIR/config.json and copies every parameter in (converted to `dtype`, on
// `device`). Missing, mis-shaped or unexpected tensors are errors naming the file and tensor.
T5Model load_t5(const std::string& dir, torch::Device device = torch::kCPU, torch::ScalarType dtype = torch::kFloat);

// Parameters under Hugging Face's names (the shared embedding once, as `shared.weight`).
std::map<std::string, torch::Tensor> t5_state_dict(T5ModelImpl& model);

// Writes config.json and the weights (fp32 unless the model is in another dtype). max_shard_bytes > 0
// splits the weights into model-0000i-of-0000n.safetensors plus the index. Every file is atomic.
void save_t5(T5ModelImpl& model, const std::string& dir, int64_t max_shard_bytes = 0);

}  // namespace hoi::lm

// A torch::nn::Module's parameters and buffers as named tensors, and loading them back with the
// checks every model folder needs (what is missing, extra, mis-shaped or not finite, named with
// the file it came from). The tokenizer, the evaluator and their trainers' checkpoints use it.
#pragma once
#include <torch/nn/module.h>

#include <map>
#include <string>

namespace hoi::io {

// Every parameter and buffer by its module path (e.g. "hand_codebook.codebook"), detached,
// contiguous, on the CPU; bool buffers as uint8 (safetensors has no bool).
std::map<std::string, torch::Tensor> module_tensors(const torch::nn::Module& module);

// Copies `tensors` into the module's parameters and buffers (converted to their dtype). Throws
// hoi::Error naming `source` and the tensor when one is missing (`missing_hint` says why that
// may be), extra, of another shape, or holds NaN / Inf.
void load_module_tensors(torch::nn::Module& module, const std::map<std::string, torch::Tensor>& tensors,
                         const std::string& source,
                         const std::string& missing_hint = "written by another model variant or size?");

}  // namespace hoi::io

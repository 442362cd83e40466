// Safetensors, the one binary format of hoigpt (datasets, checkpoints, token corpora):
// an 8-byte little-endian header length, a JSON header {name: {dtype, shape, data_offsets}},
// optional "__metadata__" (string -> string), then the raw little-endian tensor bytes.
// Reading validates every length, dtype, shape and offset; a bad file throws hoi::Error that
// names the file and what is wrong.
#pragma once
#include <torch/types.h>

#include <cstdint>
#include <map>
#include <string>
#include <vector>

namespace hoi::io {

struct SafetensorsFile {
  std::map<std::string, torch::Tensor> tensors;  // CPU, contiguous
  std::map<std::string, std::string> metadata;   // the "__metadata__" object

  bool has(const std::string& name) const { return tensors.count(name) > 0; }
  // The tensor `name`; throws hoi::Error naming `source` and the missing tensor.
  const torch::Tensor& at(const std::string& name, const std::string& source = "") const;
  // Metadata `key` as text, or as an integer; throws hoi::Error naming `source` and the key when
  // it is missing (or not an integer), with `fix` appended (e.g. "; rebuild the corpus").
  const std::string& meta(const std::string& key, const std::string& source, const std::string& fix = "") const;
  int64_t meta_int(const std::string& key, const std::string& source, const std::string& fix = "") const;
};

// Supported dtypes: F32, F16, BF16, F64, I64, I32, I16, I8, U8, BOOL.
SafetensorsFile load_safetensors(const std::string& path);
SafetensorsFile parse_safetensors(const std::string& bytes, const std::string& source);
// Writes atomically (temp file in the same folder, then rename). Tensors may live on any device.
void save_safetensors(const std::string& path, const std::map<std::string, torch::Tensor>& tensors,
                      const std::map<std::string, std::string>& metadata = {});
std::string serialize_safetensors(const std::map<std::string, torch::Tensor>& tensors,
                                  const std::map<std::string, std::string>& metadata = {});

}  // namespace hoi::io

// Safetensors reading and writing with full validation of the header and data layout, so a
// truncated or corrupt dataset, checkpoint or corpus is reported, never crashes the program.
#include "hoi/io/safetensors.h"

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <unistd.h>
#include <cstdio>
#include <algorithm>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <random>
#include <sstream>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/whole_number.h"

namespace hoi::io {
namespace {

constexpr uint64_t kMaxHeaderBytes = 100u * 1024u * 1024u;  // the format's own limit (100 MB)

struct DtypeInfo {
  const char* name;
  c10::ScalarType type;
  size_t bytes;
};

const DtypeInfo kDtypes[] = {
    {"F32", torch::kFloat32, 4}, {"F16", torch::kFloat16, 2}, {"BF16", torch::kBFloat16, 2},
    {"F64", torch::kFloat64, 8}, {"I64", torch::kInt64, 8},   {"I32", torch::kInt32, 4},
    {"I16", torch::kInt16, 2},   {"I8", torch::kInt8, 1},     {"U8", torch::kUInt8, 1},
    {"BOOL", torch::kBool, 1},
};

const DtypeInfo* dtype_by_name(const std::string& name) {
  for (const auto& d : kDtypes)
    if (name == d.name) return &d;
  return nullptr;
}

const DtypeInfo* dtype_by_type(c10::ScalarType t) {
  for (const auto& d : kDtypes)
    if (t == d.type) return &d;
  return nullptr;
}

std::string where(const std::string& source) {
  return source.empty() ? std::string("safetensors data") : "'" + source + "'";
}

// `what` as printable ASCII: a corrupt header's bytes (quoted by the JSON parser, or as a name)
// become \xNN, and a long quote is cut, so a message never prints raw bytes of a bad file.
std::string printable(const std::string& what) {
  static const char* hex = "0123456789abcdef";
  std::string out;
  for (unsigned char c : what) {
    if (out.size() > 400) {
      out += "...";
      break;
    }
    if (c >= 0x20 && c < 0x7f) {
      out += static_cast<char>(c);
    } else {
      out += "\\x";
      out += hex[c >> 4];
      out += hex[c & 15];
    }
  }
  return out;
}

[[noreturn]] void fail(const std::string& source, const std::string& what) {
  throw Error(where(source) + ": " + printable(what) +
              " (the file is not valid safetensors; re-create it or restore it from a backup)");
}

uint64_t read_u64_le(const unsigned char* p) {
  uint64_t v = 0;
  for (int i = 7; i >= 0; --i) v = (v << 8) | p[i];
  return v;
}

void append_u64_le(std::string& out, uint64_t v) {
  for (int i = 0; i < 8; ++i) out.push_back(static_cast<char>((v >> (8 * i)) & 0xff));
}

}  // namespace

const std::string& SafetensorsFile::meta(const std::string& key, const std::string& source,
                                         const std::string& fix) const {
  auto it = metadata.find(key);
  if (it == metadata.end()) throw Error(where(source) + ": metadata '" + key + "' is missing" + fix);
  return it->second;
}

int64_t SafetensorsFile::meta_int(const std::string& key, const std::string& source, const std::string& fix) const {
  const auto& text = meta(key, source, fix);
  const auto v = whole_number(text);
  if (!v) throw Error(where(source) + ": metadata '" + key + "' is '" + text + "', not an integer" + fix);
  return *v;
}

const torch::Tensor& SafetensorsFile::at(const std::string& name, const std::string& source) const {
  auto it = tensors.find(name);
  if (it == tensors.end()) {
    std::string names;
    for (const auto& kv : tensors) names += (names.empty() ? "" : ", ") + kv.first;
    throw Error(where(source) + ": has no tensor '" + name +
                "' (it has: " + (names.empty() ? std::string("none") : names) + ")");
  }
  return it->second;
}

SafetensorsFile parse_safetensors(const std::string& bytes, const std::string& source) {
  if (bytes.size() < 8)
    fail(source, "shorter than the 8-byte header length (" + std::to_string(bytes.size()) + " bytes)");
  const auto* raw = reinterpret_cast<const unsigned char*>(bytes.data());
  uint64_t header_len = read_u64_le(raw);
  if (header_len > kMaxHeaderBytes)
    fail(source, "header length " + std::to_string(header_len) + " exceeds the 100 MB limit");
  if (header_len > bytes.size() - 8)
    fail(source, "header length " + std::to_string(header_len) + " runs past the end of the file (" +
                     std::to_string(bytes.size()) + " bytes): truncated?");
  const std::string header_text = bytes.substr(8, header_len);
  nlohmann::json header;
  try {
    header = nlohmann::json::parse(header_text);
  } catch (const nlohmann::json::exception& e) {
    fail(source, std::string("header is not valid JSON: ") + e.what());
  }
  if (!header.is_object()) fail(source, "header is not a JSON object");

  const size_t data_begin = 8 + header_len;
  const size_t data_size = bytes.size() - data_begin;
  SafetensorsFile out;
  std::vector<std::pair<uint64_t, uint64_t>> spans;
  for (auto it = header.begin(); it != header.end(); ++it) {
    const std::string& name = it.key();
    const auto& entry = it.value();
    if (name == "__metadata__") {
      if (!entry.is_object()) fail(source, "__metadata__ is not an object");
      for (auto m = entry.begin(); m != entry.end(); ++m) {
        if (!m.value().is_string()) fail(source, "__metadata__ value '" + m.key() + "' is not a string");
        out.metadata[m.key()] = m.value().get<std::string>();
      }
      continue;
    }
    const std::string ctx = "tensor '" + name + "'";
    if (!entry.is_object() || !entry.contains("dtype") || !entry.contains("shape") || !entry.contains("data_offsets"))
      fail(source, ctx + " needs dtype, shape and data_offsets");
    if (!entry["dtype"].is_string()) fail(source, ctx + ": dtype is not a string");
    const DtypeInfo* dt = dtype_by_name(entry["dtype"].get<std::string>());
    if (!dt) fail(source, ctx + ": unsupported dtype '" + entry["dtype"].get<std::string>() + "'");
    const auto& shape_j = entry["shape"];
    if (!shape_j.is_array()) fail(source, ctx + ": shape is not an array");
    std::vector<int64_t> shape;
    uint64_t numel = 1, extent = 1;  // extent: the product of the sizes other than 0 (a tensor's strides)
    for (const auto& d : shape_j) {
      if (!d.is_number_unsigned()) fail(source, ctx + ": shape has a non-integer or negative entry");
      uint64_t v = d.get<uint64_t>();
      if (v > (uint64_t(1) << 40) || (v != 0 && extent > (uint64_t(1) << 48) / v))
        fail(source, ctx + ": shape is implausibly large");
      numel *= v;
      extent *= std::max<uint64_t>(v, 1);
      shape.push_back(static_cast<int64_t>(v));
    }
    const auto& off = entry["data_offsets"];
    if (!off.is_array() || off.size() != 2 || !off[0].is_number_unsigned() || !off[1].is_number_unsigned())
      fail(source, ctx + ": data_offsets must be two non-negative integers");
    uint64_t begin = off[0].get<uint64_t>(), end = off[1].get<uint64_t>();
    if (begin > end) fail(source, ctx + ": data_offsets begin > end");
    if (end > data_size)
      fail(source, ctx + ": data ends at byte " + std::to_string(end) + " but the data section has only " +
                       std::to_string(data_size) + " bytes: truncated?");
    if (end - begin != numel * dt->bytes)
      fail(source, ctx + ": " + std::to_string(end - begin) + " bytes of data for shape with " + std::to_string(numel) +
                       " " + dt->name + " elements (" + std::to_string(numel * dt->bytes) + " bytes expected)");
    spans.emplace_back(begin, end);
    auto t = torch::empty(shape, torch::TensorOptions().dtype(dt->type));
    if (numel > 0) std::memcpy(t.data_ptr(), bytes.data() + data_begin + begin, end - begin);
    out.tensors.emplace(name, t);
  }
  std::sort(spans.begin(), spans.end());
  for (size_t i = 1; i < spans.size(); ++i)
    if (spans[i].first < spans[i - 1].second) fail(source, "two tensors' data_offsets overlap");
  return out;
}

SafetensorsFile load_safetensors(const std::string& path) { return parse_safetensors(read_file(path), path); }

std::string serialize_safetensors(const std::map<std::string, torch::Tensor>& tensors,
                                  const std::map<std::string, std::string>& metadata) {
  nlohmann::json header = nlohmann::json::object();
  if (!metadata.empty()) header["__metadata__"] = metadata;
  std::vector<torch::Tensor> blobs;
  uint64_t offset = 0;
  for (const auto& [name, tensor] : tensors) {
    if (name == "__metadata__") throw Error("a tensor may not be named '__metadata__'");
    if (!tensor.defined()) throw Error("tensor '" + name + "' is undefined and cannot be saved");
    const DtypeInfo* dt = dtype_by_type(tensor.scalar_type());
    if (!dt)
      throw Error("tensor '" + name + "' has dtype " + std::string(c10::toString(tensor.scalar_type())) +
                  ", which safetensors in hoigpt does not store; convert it (e.g. to float32)");
    auto cpu = tensor.detach().to(torch::kCPU).contiguous();
    uint64_t n = static_cast<uint64_t>(cpu.numel()) * dt->bytes;
    header[name] = {{"dtype", dt->name}, {"shape", cpu.sizes().vec()}, {"data_offsets", {offset, offset + n}}};
    offset += n;
    blobs.push_back(cpu);
  }
  std::string text = header.dump();
  while ((text.size() + 8) % 8 != 0) text.push_back(' ');  // keeps tensor data 8-byte aligned
  std::string out;
  out.reserve(8 + text.size() + offset);
  append_u64_le(out, text.size());
  out += text;
  for (const auto& b : blobs)  // std::map iteration order = header insertion order above
    out.append(static_cast<const char*>(b.data_ptr()), b.numel() * b.element_size());
  return out;
}

void save_safetensors(const std::string& path, const std::map<std::string, torch::Tensor>& tensors,
                      const std::map<std::string, std::string>& metadata) {
  write_file_atomic(path, serialize_safetensors(tensors, metadata));
}

}  // namespace hoi::io

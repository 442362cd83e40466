// `.npy` headers, numpy element bytes to tensors and text, and the v1.0 writer of npy.h.
#include "hoi/io/npy.h"

#include <ATen/ATen.h>

#include <algorithm>
#include <cstring>
#include <functional>

#include "hoi/core/error.h"
#include "hoi/core/files.h"

namespace hoi::io {
namespace {

const char kMagic[] = "\x93NUMPY";
constexpr size_t kMagicLen = 6;

std::string in_quotes(const std::string& source) { return "'" + source + "'"; }

[[noreturn]] void fail(const std::string& source, const std::string& what) {
  throw Error(in_quotes(source) + ": " + what + " (the file is not a valid .npy; re-create or re-download it)");
}

bool host_little_endian() {
  const uint16_t one = 1;
  unsigned char first;
  std::memcpy(&first, &one, 1);
  return first == 1;
}

std::string shape_text(const std::vector<int64_t>& shape) {
  std::string s = "(";
  for (size_t i = 0; i < shape.size(); ++i) s += (i ? ", " : "") + std::to_string(shape[i]);
  if (shape.size() == 1) s += ",";
  return s + ")";
}

uint64_t read_unsigned(const unsigned char* p, int64_t n, bool little) {
  uint64_t v = 0;
  for (int64_t i = 0; i < n; ++i) v = (v << 8) | p[little ? n - 1 - i : i];
  return v;
}

// ---- the header's Python dict literal ------------------------------------------------------------

class HeaderParser {
 public:
  HeaderParser(const std::string& text, const std::string& source) : t_(text), source_(source) {}

  void parse(NpyHeader& h) {
    bool have_descr = false, have_order = false, have_shape = false;
    expect('{');
    while (true) {
      ws();
      if (peek() == '}') break;
      std::string key = string_literal();
      ws();
      expect(':');
      ws();
      if (key == "descr") {
        if (peek() == '[')
          fail(source_, "has a structured dtype, which hoigpt does not read (save each field as its own array)");
        h.dtype = parse_numpy_dtype(string_literal(), source_);
        have_descr = true;
      } else if (key == "fortran_order") {
        h.fortran_order = boolean();
        have_order = true;
      } else if (key == "shape") {
        h.shape = tuple();
        have_shape = true;
      } else {
        fail(source_, "header has the unknown key '" + key + "'");
      }
      ws();
      if (peek() == ',') {
        ++i_;
        continue;
      }
      ws();
      if (peek() != '}') fail(source_, "header dict is malformed at character " + std::to_string(i_));
    }
    if (!have_descr || !have_order || !have_shape)
      fail(source_, "header lacks one of 'descr', 'fortran_order', 'shape'");
  }

 private:
  char peek() const { return i_ < t_.size() ? t_[i_] : '\0'; }
  void ws() {
    while (i_ < t_.size() && (t_[i_] == ' ' || t_[i_] == '\t' || t_[i_] == '\n' || t_[i_] == '\r')) ++i_;
  }
  void expect(char c) {
    ws();
    if (peek() != c) fail(source_, std::string("header dict expects '") + c + "' at character " + std::to_string(i_));
    ++i_;
  }
  std::string string_literal() {
    char q = peek();
    if (q != '\'' && q != '"') fail(source_, "header dict expects a quoted string at character " + std::to_string(i_));
    size_t end = t_.find(q, i_ + 1);
    if (end == std::string::npos) fail(source_, "header dict has an unterminated string");
    std::string s = t_.substr(i_ + 1, end - i_ - 1);
    i_ = end + 1;
    return s;
  }
  bool boolean() {
    if (t_.compare(i_, 4, "True") == 0) {
      i_ += 4;
      return true;
    }
    if (t_.compare(i_, 5, "False") == 0) {
      i_ += 5;
      return false;
    }
    fail(source_, "header's 'fortran_order' is not True or False");
  }
  std::vector<int64_t> tuple() {
    expect('(');
    std::vector<int64_t> out;
    while (true) {
      ws();
      if (peek() == ')') {
        ++i_;
        break;
      }
      if (peek() < '0' || peek() > '9') fail(source_, "header's 'shape' holds something other than sizes");
      int64_t v = 0;
      while (peek() >= '0' && peek() <= '9') {
        if (v > (INT64_MAX - 9) / 10) fail(source_, "header's 'shape' has a size beyond 64 bits");
        v = v * 10 + (t_[i_++] - '0');
      }
      if (peek() == 'L') ++i_;  // Python 2 longs
      out.push_back(v);
      if (out.size() > 64) fail(source_, "header's 'shape' has more than 64 dimensions");
      ws();
      if (peek() == ',')
        ++i_;
      else if (peek() != ')')
        fail(source_, "header's 'shape' is malformed");
    }
    return out;
  }

  const std::string& t_;
  const std::string& source_;
  size_t i_ = 0;
};

}  // namespace

std::string numpy_dtype_of(c10::ScalarType t) {
  switch (t) {
    case at::kBool: return "|b1";
    case at::kByte: return "|u1";
    case at::kChar: return "|i1";
    case at::kShort: return "<i2";
    case at::kInt: return "<i4";
    case at::kLong: return "<i8";
    case at::kHalf: return "<f2";
    case at::kFloat: return "<f4";
    case at::kDouble: return "<f8";
    default: return "";
  }
}

PyValue nest_numpy_elements(const std::vector<int64_t>& shape, bool fortran_order,
                            const std::function<PyValue(uint64_t)>& element, const std::string& source) {
  if (shape.empty()) return element(0);
  // lists to make: one per index prefix; an empty array of a huge shape would be billions of them
  uint64_t lists = 0, prefix = 1;
  for (size_t k = 0; k + 1 < shape.size(); ++k) {
    if (shape[k] < 0) fail(source, "shape " + shape_text(shape) + " has a negative size");
    prefix = shape[k] != 0 && prefix > (uint64_t(1) << 40) / static_cast<uint64_t>(shape[k])
                 ? (uint64_t(1) << 40)
                 : prefix * static_cast<uint64_t>(shape[k]);
    lists += prefix;
  }
  if (lists > (uint64_t(1) << 20))
    fail(source, "an array of shape " + shape_text(shape) + " would be " + std::to_string(lists) + " nested lists");
  std::vector<uint64_t> stride(shape.size(), 1);
  if (fortran_order) {
    for (size_t k = 1; k < shape.size(); ++k) stride[k] = stride[k - 1] * static_cast<uint64_t>(shape[k - 1]);
  } else {
    for (size_t k = shape.size() - 1; k-- > 0;) stride[k] = stride[k + 1] * static_cast<uint64_t>(shape[k + 1]);
  }
  std::function<PyValue(size_t, uint64_t)> level = [&](size_t dim, uint64_t offset) -> PyValue {
    if (dim == shape.size()) return element(offset);
    PyValue::Items items;
    items.reserve(static_cast<size_t>(shape[dim]));
    for (int64_t i = 0; i < shape[dim]; ++i)
      items.push_back(level(dim + 1, offset + static_cast<uint64_t>(i) * stride[dim]));
    return PyValue::list(std::move(items));
  };
  return level(0, 0);
}

NumpyDtype parse_numpy_dtype(const std::string& descr, const std::string& source) {
  NumpyDtype d;
  d.text = descr;
  size_t i = 0;
  d.byte_order = '=';
  if (i < descr.size() && std::string("<>|=").find(descr[i]) != std::string::npos) d.byte_order = descr[i++];
  if (i >= descr.size()) fail(source, "dtype '" + descr + "' has no type");
  d.kind = descr[i++];
  int64_t n = -1;
  if (i < descr.size()) {
    n = 0;
    for (; i < descr.size(); ++i) {
      if (descr[i] < '0' || descr[i] > '9' || n > 1000000000) fail(source, "dtype '" + descr + "' is malformed");
      n = n * 10 + (descr[i] - '0');
    }
  }
  auto refuse = [&](const std::string& why) { return Error(in_quotes(source) + ": dtype '" + descr + "' " + why); };
  switch (d.kind) {
    case 'b':
      if (n != 1 && n != -1) throw refuse("is not a 1-byte bool");
      d.itemsize = 1;
      break;
    case 'i':
    case 'u':
      if (n != 1 && n != 2 && n != 4 && n != 8) throw refuse("is not an 8-, 16-, 32- or 64-bit integer");
      d.itemsize = n;
      break;
    case 'f':
      if (n != 2 && n != 4 && n != 8) throw refuse("is not a 16-, 32- or 64-bit float (long double is not read)");
      d.itemsize = n;
      break;
    case 'U':
      if (n < 0) throw refuse("has no length");
      d.itemsize = 4 * n;
      break;
    case 'S':
      if (n < 0) throw refuse("has no length");
      d.itemsize = n;
      break;
    case 'O': d.itemsize = 8; break;
    case 'c':
      throw refuse("is complex, which hoigpt does not read (save the real and imaginary parts as float arrays)");
    case 'M':
    case 'm': throw refuse("is a date or time, which hoigpt does not read (save it as int64)");
    default: throw refuse("is not a numpy dtype hoigpt reads (bool, int, uint, float, str, bytes, object)");
  }
  return d;
}

PyValue numpy_array_from_bytes(std::string_view data, const NumpyDtype& dtype, const std::vector<int64_t>& shape,
                               bool fortran_order, const std::string& source) {
  uint64_t count = 1, extent = 1;  // extent: the product of the sizes other than 0 (the array's strides)
  for (int64_t s : shape) {
    if (s < 0) fail(source, "shape " + shape_text(shape) + " has a negative size");
    if (s != 0 && extent > (uint64_t(1) << 62) / static_cast<uint64_t>(s))
      fail(source, "shape " + shape_text(shape) + " overflows");
    count *= static_cast<uint64_t>(s);
    extent *= static_cast<uint64_t>(std::max<int64_t>(s, 1));
  }
  const uint64_t itemsize = static_cast<uint64_t>(dtype.itemsize);
  if (itemsize != 0 && count > (uint64_t(1) << 62) / itemsize)
    fail(source, "shape " + shape_text(shape) + " overflows");
  const uint64_t need = count * itemsize;
  if (data.size() < need)
    fail(source, "holds " + std::to_string(data.size()) + " bytes of array data, but shape " + shape_text(shape) +
                     " of " + dtype.text + " needs " + std::to_string(need) + " (truncated?)");
  const auto* p = reinterpret_cast<const unsigned char*>(data.data());
  const bool little = dtype.byte_order == '<' || (dtype.byte_order != '>' && host_little_endian());
  const bool swap = little != host_little_endian();

  if (dtype.kind == 'U' || dtype.kind == 'S') {
    if (itemsize == 0 && count > (uint64_t(1) << 24))
      fail(source, "an array of " + std::to_string(count) + " empty " + dtype.text + " elements is not read");
    return nest_numpy_elements(
        shape, fortran_order,
        [&](uint64_t flat) -> PyValue {
          const unsigned char* e = p + flat * itemsize;
          if (dtype.kind == 'S') {
            size_t n = itemsize;
            while (n > 0 && e[n - 1] == 0) --n;
            return PyValue::bytes(std::string(reinterpret_cast<const char*>(e), n));
          }
          std::string out;
          size_t chars = itemsize / 4;
          while (chars > 0 && read_unsigned(e + 4 * (chars - 1), 4, little) == 0) --chars;
          for (size_t c = 0; c < chars; ++c) {
            uint64_t cp = read_unsigned(e + 4 * c, 4, little);
            if (cp > 0x10FFFF) fail(source, "text element holds a code point beyond U+10FFFF");
            append_utf8(out, static_cast<uint32_t>(cp));
          }
          return PyValue::str(std::move(out));
        },
        source);
  }
  if (dtype.kind == 'O') fail(source, "object arrays are pickled, not element bytes");

  c10::ScalarType type = at::kFloat;
  bool widen = false;
  switch (dtype.kind) {
    case 'b': type = at::kBool; break;
    case 'i':
      type = itemsize == 1 ? at::kChar : itemsize == 2 ? at::kShort : itemsize == 4 ? at::kInt : at::kLong;
      break;
    case 'u':
      type = itemsize == 1 ? at::kByte : at::kLong;
      widen = itemsize > 1;
      break;
    case 'f': type = itemsize == 2 ? at::kHalf : itemsize == 4 ? at::kFloat : at::kDouble; break;
    default: fail(source, "dtype " + dtype.text + " is not numeric");
  }
  std::vector<int64_t> dims(shape);
  if (fortran_order) std::reverse(dims.begin(), dims.end());
  at::Tensor t = at::empty(dims, at::TensorOptions().dtype(type));
  if (widen) {
    auto* out = t.data_ptr<int64_t>();
    for (uint64_t k = 0; k < count; ++k) {
      uint64_t v = read_unsigned(p + k * itemsize, static_cast<int64_t>(itemsize), little);
      if (v > static_cast<uint64_t>(INT64_MAX))
        throw Error(in_quotes(source) + ": uint64 element " + std::to_string(k) + " is " + std::to_string(v) +
                    ", beyond int64 (hoigpt reads unsigned integers as int64)");
      out[k] = static_cast<int64_t>(v);
    }
  } else if (need > 0) {
    auto* out = static_cast<unsigned char*>(t.data_ptr());
    std::memcpy(out, p, need);
    if (swap && itemsize > 1)
      for (uint64_t k = 0; k < count; ++k) std::reverse(out + k * itemsize, out + (k + 1) * itemsize);
    if (type == at::kBool)
      for (uint64_t k = 0; k < count; ++k) out[k] = out[k] != 0;
  }
  if (fortran_order && shape.size() > 1) {
    std::vector<int64_t> perm(shape.size());
    for (size_t k = 0; k < perm.size(); ++k) perm[k] = static_cast<int64_t>(perm.size() - 1 - k);
    t = t.permute(perm).contiguous();
  }
  PyValue v = PyValue::array(t, dtype.text);
  v.set_path(in_quotes(source));
  return v;
}

NpyHeader parse_npy_header(const std::string& bytes, const std::string& source) {
  if (bytes.size() < kMagicLen + 4 || bytes.compare(0, kMagicLen, kMagic, kMagicLen) != 0)
    fail(source, bytes.size() < kMagicLen + 4
                     ? "is shorter than an .npy header (" + std::to_string(bytes.size()) + " bytes)"
                     : "does not start with the .npy magic \\x93NUMPY");
  NpyHeader h;
  h.version = static_cast<unsigned char>(bytes[6]);
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  size_t len = 0, start = 0;
  if (h.version == 1) {
    len = p[8] | (size_t(p[9]) << 8);
    start = 10;
  } else if (h.version == 2 || h.version == 3) {
    if (bytes.size() < 12) fail(source, "is shorter than an .npy v2 header");
    len = p[8] | (size_t(p[9]) << 8) | (size_t(p[10]) << 16) | (size_t(p[11]) << 24);
    start = 12;
  } else {
    fail(source, "has .npy format version " + std::to_string(h.version) + ", not 1, 2 or 3");
  }
  if (len > bytes.size() - start)
    fail(source, "header of " + std::to_string(len) + " bytes runs past the end of the file (" +
                     std::to_string(bytes.size()) + " bytes): truncated?");
  HeaderParser(bytes.substr(start, len), source).parse(h);
  h.data_offset = start + len;
  return h;
}

PyValue parse_npy(const std::string& bytes, const std::string& source) {
  NpyHeader h = parse_npy_header(bytes, source);
  if (h.dtype.kind == 'O') return parse_pickle(bytes.substr(h.data_offset), source);
  return numpy_array_from_bytes(std::string_view(bytes).substr(h.data_offset), h.dtype, h.shape, h.fortran_order,
                                source);
}

PyValue load_npy(const std::string& path) { return parse_npy(read_file(path), path); }

torch::Tensor load_npy_tensor(const std::string& path) {
  PyValue v = load_npy(path);
  if (v.kind() != PyValue::Kind::Array)
    throw Error(in_quotes(path) + ": holds a " + v.kind_name() + ", not a numeric array (read it with load_npy)");
  return v.tensor();
}

namespace {

std::string npy_with_header(const std::string& descr, const std::vector<int64_t>& shape, const std::string& data) {
  std::string dict = "{'descr': '" + descr + "', 'fortran_order': False, 'shape': " + shape_text(shape) + ", }";
  size_t total = kMagicLen + 4 + dict.size() + 1;
  size_t pad = (64 - total % 64) % 64;
  dict.append(pad, ' ');
  dict += '\n';
  std::string out(kMagic, kMagicLen);
  if (dict.size() <= 0xFFFF) {
    out += '\x01';
    out += '\x00';
    out += static_cast<char>(dict.size() & 0xFF);
    out += static_cast<char>((dict.size() >> 8) & 0xFF);
  } else {
    throw Error(".npy: a header of " + std::to_string(dict.size()) + " bytes does not fit format 1.0");
  }
  return out + dict + data;
}

}  // namespace

std::string serialize_npy(const torch::Tensor& t) {
  std::string descr = numpy_dtype_of(t.scalar_type());
  if (descr.empty())
    throw Error(std::string(".npy: a ") + c10::toString(t.scalar_type()) +
                " tensor has no numpy dtype; convert it to float32 first");
  at::Tensor c = t.detach().to(at::kCPU).contiguous();
  std::string data(static_cast<const char*>(c.data_ptr()), static_cast<size_t>(c.numel()) * c.element_size());
  return npy_with_header(descr, c.sizes().vec(), data);
}

void save_npy(const std::string& path, const torch::Tensor& t) { write_file_atomic(path, serialize_npy(t)); }

std::string serialize_npy_object(const PyValue& value) {
  return npy_with_header("|O", {}, serialize_pickle_object_array(value));
}

void save_npy_object(const std::string& path, const PyValue& value) {
  write_file_atomic(path, serialize_npy_object(value));
}

}  // namespace hoi::io

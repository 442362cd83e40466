// The restricted unpickler and the protocol-2 pickler of pickle.h. The unpickler is a stack
// machine over the opcodes plain data uses; globals are looked up in a fixed table of numpy's
// reconstruction functions and nothing is ever called outside it, so a hostile file can only
// fail to load. Every length is checked against the bytes left, allocations made from memoised
// objects are charged to a budget, nesting is capped, and reference cycles are broken on failure.
#include "hoi/io/pickle.h"

#include <ATen/ATen.h>

#include <cmath>
#include <cstdlib>
#include <cstring>
#include <functional>
#include <unordered_map>

#include <algorithm>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/io/npy.h"

namespace hoi::io {

// The unpickler's objects that are not data: a global from the allowed table, a numpy dtype
// (code and byte order), a numpy array made by _reconstruct and filled in by BUILD, or an
// instance of a record class the caller accepts (PickleOptions), read as a dict of its state.
struct PyValue::Opaque {
  enum class Type { Global, Dtype, Array, Record };
  Type type = Type::Global;
  int global = 0;         // Type::Global: which entry of the allowed table
  std::string name;       // Type::Global: "module.name"
  std::string code;       // Type::Dtype: numpy's code as pickled ("f4", "U5", "O8")
  char byte_order = '=';  // Type::Dtype: set by BUILD
  bool built = false;     // Type::Array: BUILD has given it shape, dtype and data
  PyValue value;          // Type::Array: the array, or an object array's payload; Type::Record: its dict
};

void append_utf8(std::string& out, uint32_t cp) {
  if (cp < 0x80) {
    out.push_back(static_cast<char>(cp));
  } else if (cp < 0x800) {
    out.push_back(static_cast<char>(0xC0 | (cp >> 6)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  } else if (cp < 0x10000) {
    out.push_back(static_cast<char>(0xE0 | (cp >> 12)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  } else {
    out.push_back(static_cast<char>(0xF0 | (cp >> 18)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 12) & 0x3F)));
    out.push_back(static_cast<char>(0x80 | ((cp >> 6) & 0x3F)));
    out.push_back(static_cast<char>(0x80 | (cp & 0x3F)));
  }
}

namespace {

constexpr int kMaxDepth = 200;  // nesting of containers in one value

std::string in_quotes(const std::string& source) { return "'" + source + "'"; }

const std::string kUnnamed = "value";


// Latin-1 bytes of UTF-8 text whose code points are all below 256; false otherwise.
bool utf8_to_latin1(const std::string& text, std::string& out) {
  out.clear();
  out.reserve(text.size());
  const auto* p = reinterpret_cast<const unsigned char*>(text.data());
  size_t n = text.size();
  for (size_t i = 0; i < n;) {
    unsigned char c = p[i];
    if (c < 0x80) {
      out.push_back(static_cast<char>(c));
      ++i;
    } else if ((c & 0xE0) == 0xC0 && i + 1 < n && (p[i + 1] & 0xC0) == 0x80) {
      uint32_t cp = ((c & 0x1Fu) << 6) | (p[i + 1] & 0x3Fu);
      if (cp > 0xFF) return false;
      out.push_back(static_cast<char>(cp));
      i += 2;
    } else {
      return false;
    }
  }
  return true;
}

std::string latin1_to_utf8(const std::string& bytes) {
  std::string out;
  out.reserve(bytes.size() * 2);
  for (unsigned char c : bytes) append_utf8(out, c);
  return out;
}

bool is_ascii(const std::string& s) {
  for (unsigned char c : s)
    if (c >= 0x80) return false;
  return true;
}

// ---- the allowed globals -----------------------------------------------------------------------

enum Global {
  kReconstruct,
  kNdarray,
  kDtype,
  kScalar,
  kFrombuffer,
  kCodecsEncode,
  kBytearray,
  kBytes,
  kSet,
  kRecordClass,    // a class of PickleOptions::record_classes
  kReconstructor,  // copyreg._reconstructor (protocols 0-1 instances), only beside record classes
  kObject,         // builtins.object, _reconstructor's base, only beside record classes
};

struct AllowedGlobal {
  const char* module;
  const char* name;
  Global which;
};

const AllowedGlobal kAllowed[] = {
    {"numpy.core.multiarray", "_reconstruct", kReconstruct},
    {"numpy._core.multiarray", "_reconstruct", kReconstruct},
    {"numpy", "ndarray", kNdarray},
    {"numpy", "dtype", kDtype},
    {"numpy.core.multiarray", "scalar", kScalar},
    {"numpy._core.multiarray", "scalar", kScalar},
    {"numpy.core.numeric", "_frombuffer", kFrombuffer},  // protocol 5 arrays
    {"numpy._core.numeric", "_frombuffer", kFrombuffer},
    {"_codecs", "encode", kCodecsEncode},
    {"builtins", "bytearray", kBytearray},
    {"__builtin__", "bytearray", kBytearray},
    {"builtins", "bytes", kBytes},  // protocols 0-2 write b'' as bytes()
    {"__builtin__", "bytes", kBytes},
    {"builtins", "set", kSet},  // protocols 0-3 write sets as set([...]); read as lists
    {"__builtin__", "set", kSet},
    {"builtins", "frozenset", kSet},
    {"__builtin__", "frozenset", kSet},
};

// ---- the unpickler -----------------------------------------------------------------------------

class Unpickler {
 public:
  Unpickler(const std::string& bytes, const std::string& source, const PickleOptions& options)
      : b_(bytes), source_(source), options_(options), budget_(4 * bytes.size() + (1u << 20)) {}
  ~Unpickler() { break_cycles(); }
  PyValue run();

 private:
  using Opaque = PyValue::Opaque;

  [[noreturn]] void fail(
      const std::string& what,
      const std::string& fix = " (the data is truncated or corrupt; re-create or re-download it)") const;
  [[noreturn]] void refuse(const std::string& what) const;
  void need(uint64_t n) const;
  uint8_t u8() {
    need(1);
    return static_cast<uint8_t>(b_[pos_++]);
  }
  uint64_t le(int n);
  std::string take(uint64_t n);
  std::string line();
  int64_t text_int(const std::string& s) const;

  PyValue pop();
  PyValue& top();
  std::vector<PyValue> pop_mark();
  void push(PyValue v) { stack_.push_back(std::move(v)); }
  PyValue make_list(PyValue::Items items = {});
  PyValue make_tuple(PyValue::Items items);
  PyValue make_dict();
  PyValue make_object(std::shared_ptr<Opaque> o);
  PyValue make_record(const std::string& cls);
  void charge(uint64_t n);

  PyValue python2_string(std::string bytes) const;
  std::string decode_repr_string(const std::string& text) const;
  std::string decode_raw_unicode_escape(const std::string& text) const;
  int64_t decode_long(const std::string& bytes) const;
  PyValue global(const std::string& module, const std::string& name);
  PyValue call(const PyValue& callable, const PyValue& args);
  void build(PyValue& obj, const PyValue& state);
  NumpyDtype dtype_of(const PyValue& v) const;
  std::string raw_bytes(const PyValue& v, const char* what) const;
  std::vector<int64_t> shape_of(const PyValue& v) const;
  PyValue array_from(const PyValue& data, const NumpyDtype& dtype, const std::vector<int64_t>& shape, bool fortran);
  PyValue object_array(const PyValue::Items& items, const std::vector<int64_t>& shape, bool fortran);
  const PyValue::Items& args_of(const PyValue& args, size_t lo, size_t hi, const std::string& what) const;

  void resolve(PyValue& v, const std::string& path, int depth);
  void break_cycles();

  const std::string& b_;
  std::string source_;
  const PickleOptions& options_;
  size_t pos_ = 0;
  size_t op_pos_ = 0;
  uint8_t op_ = 0;
  uint64_t budget_;
  bool finished_ = false;
  std::vector<PyValue> stack_;
  std::vector<size_t> marks_;
  std::unordered_map<uint64_t, PyValue> memo_;
  std::vector<std::shared_ptr<PyValue::Seq>> seqs_;
  std::vector<std::shared_ptr<PyValue::Map>> maps_;
  std::vector<std::shared_ptr<Opaque>> opaques_;
  std::unordered_map<const void*, int> visit_;  // resolve: 1 in progress, 2 done
};

const char* opcode_name(uint8_t op) {
  switch (op) {
    case '(': return "MARK";
    case '.': return "STOP";
    case '0': return "POP";
    case '1': return "POP_MARK";
    case '2': return "DUP";
    case 'F': return "FLOAT";
    case 'I': return "INT";
    case 'J': return "BININT";
    case 'K': return "BININT1";
    case 'L': return "LONG";
    case 'M': return "BININT2";
    case 'N': return "NONE";
    case 'P': return "PERSID";
    case 'Q': return "BINPERSID";
    case 'R': return "REDUCE";
    case 'S': return "STRING";
    case 'T': return "BINSTRING";
    case 'U': return "SHORT_BINSTRING";
    case 'V': return "UNICODE";
    case 'X': return "BINUNICODE";
    case 'a': return "APPEND";
    case 'b': return "BUILD";
    case 'c': return "GLOBAL";
    case 'd': return "DICT";
    case '}': return "EMPTY_DICT";
    case 'e': return "APPENDS";
    case 'g': return "GET";
    case 'h': return "BINGET";
    case 'i': return "INST";
    case 'j': return "LONG_BINGET";
    case 'l': return "LIST";
    case ']': return "EMPTY_LIST";
    case 'o': return "OBJ";
    case 'p': return "PUT";
    case 'q': return "BINPUT";
    case 'r': return "LONG_BINPUT";
    case 's': return "SETITEM";
    case 't': return "TUPLE";
    case ')': return "EMPTY_TUPLE";
    case 'u': return "SETITEMS";
    case 'G': return "BINFLOAT";
    case 'B': return "BINBYTES";
    case 'C': return "SHORT_BINBYTES";
    case 0x80: return "PROTO";
    case 0x81: return "NEWOBJ";
    case 0x82: return "EXT1";
    case 0x83: return "EXT2";
    case 0x84: return "EXT4";
    case 0x85: return "TUPLE1";
    case 0x86: return "TUPLE2";
    case 0x87: return "TUPLE3";
    case 0x88: return "NEWTRUE";
    case 0x89: return "NEWFALSE";
    case 0x8a: return "LONG1";
    case 0x8b: return "LONG4";
    case 0x8c: return "SHORT_BINUNICODE";
    case 0x8d: return "BINUNICODE8";
    case 0x8e: return "BINBYTES8";
    case 0x8f: return "EMPTY_SET";
    case 0x90: return "ADDITEMS";
    case 0x91: return "FROZENSET";
    case 0x92: return "NEWOBJ_EX";
    case 0x93: return "STACK_GLOBAL";
    case 0x94: return "MEMOIZE";
    case 0x95: return "FRAME";
    case 0x96: return "BYTEARRAY8";
    case 0x97: return "NEXT_BUFFER";
    case 0x98: return "READONLY_BUFFER";
    default: return nullptr;
  }
}

std::string opcode_text(uint8_t op) {
  const char* name = opcode_name(op);
  char hex[8];
  std::snprintf(hex, sizeof hex, "0x%02x", op);
  return name ? std::string(name) + " (" + hex + ")" : std::string("unknown ") + hex;
}

void Unpickler::fail(const std::string& what, const std::string& fix) const {
  throw Error(in_quotes(source_) + ": pickle byte " + std::to_string(op_pos_) + ", opcode " + opcode_text(op_) + ": " +
              what + fix);
}

void Unpickler::refuse(const std::string& what) const {
  fail(what,
       ": hoigpt reads only plain data and numpy arrays from pickles and never runs code (allowed "
       "globals: numpy's _reconstruct, ndarray, dtype, scalar and _frombuffer, _codecs.encode to "
       "latin-1, bytes, bytearray, set, frozenset); if the file is trusted, re-save its contents as "
       "plain arrays (np.save / np.savez)");
}

void Unpickler::need(uint64_t n) const {
  uint64_t left = b_.size() - pos_;
  if (n > left) fail("needs " + std::to_string(n) + " more bytes but only " + std::to_string(left) + " are left");
}

uint64_t Unpickler::le(int n) {
  need(static_cast<uint64_t>(n));
  uint64_t v = 0;
  for (int i = n - 1; i >= 0; --i) v = (v << 8) | static_cast<uint8_t>(b_[pos_ + i]);
  pos_ += n;
  return v;
}

std::string Unpickler::take(uint64_t n) {
  need(n);
  std::string s = b_.substr(pos_, n);
  pos_ += n;
  return s;
}

std::string Unpickler::line() {
  size_t end = b_.find('\n', pos_);
  if (end == std::string::npos) fail("a text argument has no end of line");
  std::string s = b_.substr(pos_, end - pos_);
  pos_ = end + 1;
  return s;
}

int64_t Unpickler::text_int(const std::string& s) const {
  size_t i = 0;
  bool neg = false;
  if (i < s.size() && (s[i] == '-' || s[i] == '+')) neg = s[i++] == '-';
  if (i == s.size()) fail("'" + s + "' is not an integer");
  uint64_t mag = 0;
  const uint64_t limit = neg ? (uint64_t(1) << 63) : (uint64_t(1) << 63) - 1;
  for (; i < s.size(); ++i) {
    if (s[i] < '0' || s[i] > '9') fail("'" + s + "' is not an integer");
    uint64_t d = static_cast<uint64_t>(s[i] - '0');
    if (mag > (limit - d) / 10) fail("integer " + s + " does not fit in 64 bits");
    mag = mag * 10 + d;
  }
  return neg ? static_cast<int64_t>(0 - mag) : static_cast<int64_t>(mag);
}

PyValue Unpickler::pop() {
  size_t base = marks_.empty() ? 0 : marks_.back();
  if (stack_.size() <= base) fail("the stack is empty (stack underflow)");
  PyValue v = std::move(stack_.back());
  stack_.pop_back();
  return v;
}

PyValue& Unpickler::top() {
  size_t base = marks_.empty() ? 0 : marks_.back();
  if (stack_.size() <= base) fail("the stack is empty (stack underflow)");
  return stack_.back();
}

std::vector<PyValue> Unpickler::pop_mark() {
  if (marks_.empty()) fail("no MARK to pop to");
  size_t m = marks_.back();
  marks_.pop_back();
  std::vector<PyValue> items(std::make_move_iterator(stack_.begin() + static_cast<std::ptrdiff_t>(m)),
                             std::make_move_iterator(stack_.end()));
  stack_.resize(m);
  return items;
}

PyValue Unpickler::make_list(PyValue::Items items) {
  PyValue v = PyValue::list(std::move(items));
  seqs_.push_back(v.seq_ptr());
  return v;
}

PyValue Unpickler::make_tuple(PyValue::Items items) {
  PyValue v = PyValue::tuple(std::move(items));
  seqs_.push_back(v.seq_ptr());
  return v;
}

PyValue Unpickler::make_dict() {
  PyValue v = PyValue::dict();
  maps_.push_back(v.map_ptr());
  return v;
}

PyValue Unpickler::make_object(std::shared_ptr<Opaque> o) {
  opaques_.push_back(o);
  return PyValue::object(std::move(o));
}

PyValue Unpickler::make_record(const std::string& cls) {
  auto o = std::make_shared<Opaque>();
  o->type = Opaque::Type::Record;
  o->name = cls;
  o->built = true;
  o->value = make_dict();
  o->value.set("__class__", PyValue::str(cls));
  return make_object(std::move(o));
}

void Unpickler::charge(uint64_t n) {
  if (n > budget_)
    fail("builds more data than " + std::to_string(4 * b_.size()) +
         " bytes (four times the input) from memoised objects");
  budget_ -= n;
}

// Python 2's byte strings: ASCII ones read as str (as Python 3 does), others as bytes.
PyValue Unpickler::python2_string(std::string bytes) const {
  if (is_ascii(bytes)) return PyValue::str(std::move(bytes));
  return PyValue::bytes(std::move(bytes));
}

std::string Unpickler::decode_repr_string(const std::string& text) const {
  if (text.size() < 2 || (text[0] != '\'' && text[0] != '"') || text.back() != text[0])
    fail("STRING argument " + text.substr(0, 40) + " is not a quoted string");
  std::string out;
  for (size_t i = 1; i + 1 < text.size(); ++i) {
    char c = text[i];
    if (c != '\\' || i + 2 >= text.size()) {
      out.push_back(c);
      continue;
    }
    char e = text[++i];
    auto hex = [&](char h) -> int {
      if (h >= '0' && h <= '9') return h - '0';
      if (h >= 'a' && h <= 'f') return h - 'a' + 10;
      if (h >= 'A' && h <= 'F') return h - 'A' + 10;
      return -1;
    };
    switch (e) {
      case 'n': out.push_back('\n'); break;
      case 't': out.push_back('\t'); break;
      case 'r': out.push_back('\r'); break;
      case 'a': out.push_back('\a'); break;
      case 'b': out.push_back('\b'); break;
      case 'f': out.push_back('\f'); break;
      case 'v': out.push_back('\v'); break;
      case '\\':
      case '\'':
      case '"': out.push_back(e); break;
      case 'x': {
        if (i + 2 >= text.size() || hex(text[i + 1]) < 0 || hex(text[i + 2]) < 0) fail("bad \\x escape in STRING");
        out.push_back(static_cast<char>(hex(text[i + 1]) * 16 + hex(text[i + 2])));
        i += 2;
        break;
      }
      default:
        if (e >= '0' && e <= '7') {
          int v = e - '0';
          for (int k = 0; k < 2 && i + 2 < text.size() && text[i + 1] >= '0' && text[i + 1] <= '7'; ++k)
            v = v * 8 + (text[++i] - '0');
          out.push_back(static_cast<char>(v & 0xFF));
        } else {
          out.push_back('\\');
          out.push_back(e);
        }
    }
  }
  return out;
}

// Protocol 0's UNICODE argument: latin-1 bytes with \uXXXX and \UXXXXXXXX escapes, as UTF-8.
std::string Unpickler::decode_raw_unicode_escape(const std::string& text) const {
  std::string out;
  for (size_t i = 0; i < text.size(); ++i) {
    unsigned char c = static_cast<unsigned char>(text[i]);
    if (c == '\\' && i + 1 < text.size() && (text[i + 1] == 'u' || text[i + 1] == 'U')) {
      size_t digits = text[i + 1] == 'u' ? 4 : 8;
      if (i + 2 + digits > text.size()) fail("truncated \\u escape in UNICODE");
      uint32_t cp = 0;
      for (size_t k = 0; k < digits; ++k) {
        char h = text[i + 2 + k];
        int d = (h >= '0' && h <= '9')   ? h - '0'
                : (h >= 'a' && h <= 'f') ? h - 'a' + 10
                : (h >= 'A' && h <= 'F') ? h - 'A' + 10
                                         : -1;
        if (d < 0) fail("bad \\u escape in UNICODE");
        cp = cp * 16 + static_cast<uint32_t>(d);
      }
      if (cp > 0x10FFFF) fail("\\U escape beyond U+10FFFF in UNICODE");
      append_utf8(out, cp);
      i += 1 + digits;
    } else {
      append_utf8(out, c);
    }
  }
  return out;
}

int64_t Unpickler::decode_long(const std::string& bytes) const {
  const size_t n = bytes.size();
  if (n == 0) return 0;
  const auto* p = reinterpret_cast<const unsigned char*>(bytes.data());
  const bool neg = (p[n - 1] & 0x80) != 0;
  for (size_t i = 8; i < n; ++i)
    if (p[i] != (neg ? 0xFF : 0x00)) fail("integer of " + std::to_string(n) + " bytes does not fit in 64 bits");
  if (n > 8 && ((p[7] & 0x80) != 0) != neg) fail("integer of " + std::to_string(n) + " bytes does not fit in 64 bits");
  uint64_t v = neg ? ~uint64_t(0) : 0;
  for (size_t i = 0; i < std::min<size_t>(n, 8); ++i) {
    v &= ~(uint64_t(0xFF) << (8 * i));
    v |= uint64_t(p[i]) << (8 * i);
  }
  return static_cast<int64_t>(v);
}

PyValue Unpickler::global(const std::string& module, const std::string& name) {
  auto make = [&](int which) {
    auto o = std::make_shared<Opaque>();
    o->type = Opaque::Type::Global;
    o->global = which;
    o->name = module + "." + name;
    return make_object(std::move(o));
  };
  for (const auto& g : kAllowed)
    if (module == g.module && name == g.name) return make(g.which);
  const auto& records = options_.record_classes;
  if (!records.empty()) {
    if (std::find(records.begin(), records.end(), module + "." + name) != records.end()) return make(kRecordClass);
    if ((module == "copy_reg" || module == "copyreg") && name == "_reconstructor") return make(kReconstructor);
    if ((module == "__builtin__" || module == "builtins") && name == "object") return make(kObject);
  }
  std::string shown = module.substr(0, 80) + "." + name.substr(0, 80);
  refuse("refuses the global '" + shown + "'");
}

const PyValue::Items& Unpickler::args_of(const PyValue& args, size_t lo, size_t hi, const std::string& what) const {
  if (args.kind() != PyValue::Kind::Tuple) fail(what + " gets a " + args.kind_name() + " of arguments, not a tuple");
  const auto& items = args.items();
  if (items.size() < lo || items.size() > hi)
    fail(what + " gets " + std::to_string(items.size()) + " arguments, not " + std::to_string(lo) +
         (hi != lo ? "-" + std::to_string(hi) : ""));
  return items;
}

NumpyDtype Unpickler::dtype_of(const PyValue& v) const {
  if (v.kind() != PyValue::Kind::Object || v.object_ptr()->type != Opaque::Type::Dtype)
    fail("expects a numpy dtype, got a " + std::string(v.kind_name()));
  const auto& o = *v.object_ptr();
  std::string descr = std::string(1, o.byte_order) + o.code;
  try {
    return parse_numpy_dtype(descr, source_);
  } catch (const Error& e) {
    fail(std::string("dtype: ") + e.what(), "");
  }
}

std::string Unpickler::raw_bytes(const PyValue& v, const char* what) const {
  if (v.kind() == PyValue::Kind::Bytes) return v.as_bytes();
  if (v.kind() == PyValue::Kind::Str) {
    std::string out;
    if (!utf8_to_latin1(v.as_str(), out)) fail(std::string(what) + " is text beyond latin-1, not raw bytes");
    return out;
  }
  fail(std::string(what) + " is a " + v.kind_name() + ", not bytes");
}

std::vector<int64_t> Unpickler::shape_of(const PyValue& v) const {
  if (v.kind() != PyValue::Kind::Tuple && v.kind() != PyValue::Kind::List)
    fail("an array shape is a " + std::string(v.kind_name()) + ", not a tuple");
  std::vector<int64_t> shape;
  for (const auto& d : v.items()) {
    if (d.kind() != PyValue::Kind::Int || d.as_int() < 0) fail("an array shape holds something other than a size");
    shape.push_back(d.as_int());
  }
  if (shape.size() > 32) fail("an array has " + std::to_string(shape.size()) + " dimensions (numpy allows 32 at most)");
  return shape;
}

PyValue Unpickler::array_from(const PyValue& data, const NumpyDtype& dtype, const std::vector<int64_t>& shape,
                              bool fortran) {
  std::string latin1;
  if (data.kind() != PyValue::Kind::Bytes) latin1 = raw_bytes(data, "array data");
  const std::string& raw = data.kind() == PyValue::Kind::Bytes ? data.as_bytes() : latin1;
  if (dtype.itemsize <= 0) fail("an array of dtype " + dtype.text + " has elements of 0 bytes, which hoigpt does not read");
  uint64_t count = 1;
  for (int64_t d : shape) {
    if (d != 0 && count > (uint64_t(1) << 62) / static_cast<uint64_t>(d)) fail("array shape overflows");
    count *= static_cast<uint64_t>(d);
  }
  if (count > (uint64_t(1) << 62) / static_cast<uint64_t>(dtype.itemsize) ||
      count * static_cast<uint64_t>(dtype.itemsize) != raw.size())
    fail("array data has " + std::to_string(raw.size()) + " bytes, not the " +
         std::to_string(count * static_cast<uint64_t>(dtype.itemsize)) + " its shape and dtype " + dtype.text +
         " need");
  charge(raw.size());
  try {
    return numpy_array_from_bytes(raw, dtype, shape, fortran, source_);
  } catch (const Error& e) {
    fail(e.what(), "");
  }
}

PyValue Unpickler::object_array(const PyValue::Items& items, const std::vector<int64_t>& shape, bool fortran) {
  uint64_t count = 1;
  for (int64_t d : shape) {
    if (d != 0 && count > (uint64_t(1) << 62) / static_cast<uint64_t>(d)) fail("object array shape overflows");
    count *= static_cast<uint64_t>(d);
  }
  if (count != items.size())
    fail("object array of " + std::to_string(count) + " elements holds " + std::to_string(items.size()) + " items");
  if (shape.empty()) return items[0];
  charge(8 * items.size());  // the nested lists copy every item
  try {
    return nest_numpy_elements(
        shape, fortran, [&](uint64_t flat) { return items[flat]; }, source_);
  } catch (const Error& e) {
    fail(e.what(), "");
  }
}

PyValue Unpickler::call(const PyValue& callable, const PyValue& args) {
  if (callable.kind() != PyValue::Kind::Object || callable.object_ptr()->type != Opaque::Type::Global)
    fail("calls a " + std::string(callable.kind_name()) + ", which is not a global");
  const Opaque& g = *callable.object_ptr();
  auto is_global = [](const PyValue& v, int which) {
    return v.kind() == PyValue::Kind::Object && v.object_ptr()->type == Opaque::Type::Global &&
           v.object_ptr()->global == which;
  };
  switch (g.global) {
    case kReconstructor: {  // _reconstructor(cls, object, None): an instance whose state BUILD sets
      const auto& a = args_of(args, 3, 3, g.name);
      if (!is_global(a[0], kRecordClass)) refuse(g.name + " is asked for a class hoigpt does not read as data");
      if (!is_global(a[1], kObject) || !a[2].is_none())
        refuse(g.name + " is asked for an instance built from another base than object");
      return make_record(a[0].object_ptr()->name);
    }
    case kRecordClass: refuse("calls the class " + g.name + " (its instances are read only as their state)");
    case kObject: refuse("calls builtins.object");
    case kReconstruct: {
      const auto& a = args_of(args, 3, 3, g.name);
      if (a[0].kind() != PyValue::Kind::Object || a[0].object_ptr()->type != Opaque::Type::Global ||
          a[0].object_ptr()->global != kNdarray)
        refuse(g.name + " is asked for a " +
               std::string(a[0].kind() == PyValue::Kind::Object ? "subclass" : a[0].kind_name()) +
               " instead of numpy.ndarray");
      auto o = std::make_shared<Opaque>();
      o->type = Opaque::Type::Array;
      return make_object(std::move(o));
    }
    case kNdarray: refuse("calls numpy.ndarray directly (it is read only as the type _reconstruct builds)");
    case kDtype: {
      const auto& a = args_of(args, 1, 3, g.name);
      if (a[0].kind() != PyValue::Kind::Str || a[0].as_str().size() > 16)
        fail("numpy.dtype is given a code that is not a short str");
      auto o = std::make_shared<Opaque>();
      o->type = Opaque::Type::Dtype;
      o->code = a[0].as_str();
      return make_object(std::move(o));
    }
    case kScalar: {
      const auto& a = args_of(args, 1, 2, g.name);
      NumpyDtype dtype = dtype_of(a[0]);
      if (dtype.kind == 'O') {
        if (a.size() != 2) fail("an object scalar has no value");
        return a[1];
      }
      if (a.size() != 2) fail("a numpy scalar has no data");
      PyValue v = array_from(a[1], dtype, {}, false);
      if (v.kind() != PyValue::Kind::Array) return v;  // a str / bytes scalar
      return PyValue::scalar(v.tensor(), v.dtype());
    }
    case kFrombuffer: {
      const auto& a = args_of(args, 4, 4, g.name);
      NumpyDtype dtype = dtype_of(a[1]);
      if (dtype.kind == 'O') fail("_frombuffer is asked for an object array");
      if (a[3].kind() != PyValue::Kind::Str || (a[3].as_str() != "C" && a[3].as_str() != "F"))
        fail("_frombuffer's order is not 'C' or 'F'");
      return array_from(a[0], dtype, shape_of(a[2]), a[3].as_str() == "F");
    }
    case kCodecsEncode: {
      const auto& a = args_of(args, 2, 2, g.name);
      if (a[1].kind() != PyValue::Kind::Str)
        fail("_codecs.encode's encoding is a " + std::string(a[1].kind_name()) + ", not a str");
      const std::string& enc = a[1].as_str();
      if (enc != "latin1" && enc != "latin-1")
        refuse("refuses _codecs.encode with encoding '" + enc.substr(0, 40) + "' (only 'latin1' carries bytes)");
      if (a[0].kind() != PyValue::Kind::Str)
        fail("_codecs.encode is given a " + std::string(a[0].kind_name()) + ", not a str");
      charge(a[0].as_str().size());
      return PyValue::bytes(raw_bytes(a[0], "_codecs.encode's text"));
    }
    case kBytearray: {
      const auto& a = args_of(args, 0, 2, g.name);
      if (a.empty()) return PyValue::bytes("");
      if (a.size() == 2) {
        if (a[1].kind() != PyValue::Kind::Str || (a[1].as_str() != "latin1" && a[1].as_str() != "latin-1"))
          refuse("refuses bytearray with an encoding other than latin-1");
        if (a[0].kind() != PyValue::Kind::Str)
          fail("bytearray with an encoding is given a " + std::string(a[0].kind_name()));
      } else if (a[0].kind() != PyValue::Kind::Bytes) {
        fail("bytearray is given a " + std::string(a[0].kind_name()) + ", not bytes");
      }
      charge(a[0].kind() == PyValue::Kind::Str ? a[0].as_str().size() : a[0].as_bytes().size());
      return PyValue::bytes(raw_bytes(a[0], "bytearray's argument"));
    }
    case kBytes: {
      const auto& a = args_of(args, 0, 1, g.name);
      if (a.empty()) return PyValue::bytes("");
      if (a[0].kind() != PyValue::Kind::Bytes)
        fail("calls bytes on a " + std::string(a[0].kind_name()) + ", not bytes");
      return a[0];
    }
    case kSet: {
      const auto& a = args_of(args, 0, 1, g.name);
      if (a.empty()) return make_list();
      if (a[0].kind() != PyValue::Kind::List && a[0].kind() != PyValue::Kind::Tuple)
        fail("builds a set from a " + std::string(a[0].kind_name()) + ", not a list");
      charge(8 * a[0].items().size());  // a copy: a memoised list reused N times is N copies
      return make_list(a[0].items());
    }
  }
  refuse("calls an unknown global");
}

void Unpickler::build(PyValue& obj, const PyValue& state) {
  if (obj.kind() != PyValue::Kind::Object)
    fail("sets the state of a " + std::string(obj.kind_name()), " (BUILD is read only for numpy arrays and dtypes)");
  Opaque& o = *obj.object_ptr();
  if (o.type == Opaque::Type::Record) {  // the instance's __dict__ (and slots): copied into its dict
    auto merge = [&](const PyValue& d) {
      if (d.is_none()) return;
      if (!d.is_dict()) fail("the state of a " + o.name + " is a " + d.kind_name() + ", not a dict");
      charge(16 * d.entries().size());
      for (const auto& [key, value] : d.entries()) o.value.set(key, value);
    };
    if (state.kind() == PyValue::Kind::Tuple && state.size() == 2) {
      merge(state.item(0));
      merge(state.item(1));
    } else {
      merge(state);
    }
    return;
  }
  if (o.type == Opaque::Type::Dtype) {
    if (state.kind() != PyValue::Kind::Tuple || state.size() < 5)
      fail("a numpy dtype's state is not a tuple of 5 or more");
    const auto& s = state.items();
    if (s[1].kind() != PyValue::Kind::Str || s[1].as_str().size() != 1 ||
        std::string("<>|=").find(s[1].as_str()[0]) == std::string::npos)
      fail("a numpy dtype's byte order is not one of < > | =");
    if (!s[2].is_none() || !s[3].is_none() || !s[4].is_none())
      fail("structured and sub-array dtypes are not read", " (store each field as its own array)");
    o.byte_order = s[1].as_str()[0];
    return;
  }
  if (o.type != Opaque::Type::Array || o.built)
    fail(
        "sets the state of " + (o.type == Opaque::Type::Global ? "the global " + o.name : std::string("a built array")),
        " (BUILD is read only for numpy arrays and dtypes)");
  if (state.kind() != PyValue::Kind::Tuple || (state.size() != 5 && state.size() != 4))
    fail("a numpy array's state is not a tuple of 4 or 5");
  const auto& s = state.items();
  const size_t k = state.size() == 5 ? 1 : 0;
  std::vector<int64_t> shape = shape_of(s[k]);
  NumpyDtype dtype = dtype_of(s[k + 1]);
  if (s[k + 2].kind() != PyValue::Kind::Bool && s[k + 2].kind() != PyValue::Kind::Int)
    fail("a numpy array's Fortran flag is not a bool");
  bool fortran = s[k + 2].as_int() != 0;
  if (dtype.kind == 'O') {
    if (s[k + 3].kind() != PyValue::Kind::List) fail("an object array's items are not a list");
    o.value = object_array(s[k + 3].items(), shape, fortran);
  } else {
    o.value = array_from(s[k + 3], dtype, shape, fortran);
  }
  o.built = true;
}

PyValue Unpickler::run() {
  while (true) {
    op_pos_ = pos_;
    op_ = 0;
    if (pos_ >= b_.size())
      throw Error(in_quotes(source_) + ": pickle data ends at byte " + std::to_string(pos_) +
                  " before STOP (the data is truncated; re-create or re-download it)");
    op_ = u8();
    switch (op_) {
      case 0x80: {
        uint8_t proto = u8();
        if (proto > 5)
          fail("protocol " + std::to_string(proto) + " is newer than 5", " (re-save it with protocol 5 or lower)");
        break;
      }
      case 0x95: need(le(8)); break;  // FRAME: the length is only a read-ahead hint
      case '(': marks_.push_back(stack_.size()); break;
      case '.': {
        PyValue result = pop();
        resolve(result, in_quotes(source_), 0);
        finished_ = true;
        return result;
      }
      case '0':  // POP; with nothing above the last MARK it drops the MARK, as Python does
        if (!marks_.empty() && stack_.size() == marks_.back())
          pop_mark();
        else
          pop();
        break;
      case '1': pop_mark(); break;
      case '2': {
        PyValue v = top();
        push(std::move(v));
        break;
      }
      case 'F': {
        std::string s = line();
        char* end = nullptr;
        double d = std::strtod(s.c_str(), &end);
        if (s.empty() || end != s.c_str() + s.size()) fail("'" + s.substr(0, 40) + "' is not a float");
        push(PyValue::real(d));
        break;
      }
      case 'I': {
        std::string s = line();
        if (s == "00")
          push(PyValue::boolean(false));
        else if (s == "01")
          push(PyValue::boolean(true));
        else
          push(PyValue::integer(text_int(s)));
        break;
      }
      case 'L': {
        std::string s = line();
        if (!s.empty() && s.back() == 'L') s.pop_back();
        push(PyValue::integer(text_int(s)));
        break;
      }
      case 'J': push(PyValue::integer(static_cast<int32_t>(static_cast<uint32_t>(le(4))))); break;
      case 'K': push(PyValue::integer(u8())); break;
      case 'M': push(PyValue::integer(static_cast<int64_t>(le(2)))); break;
      case 0x8a: push(PyValue::integer(decode_long(take(u8())))); break;
      case 0x8b: {
        int32_t n = static_cast<int32_t>(static_cast<uint32_t>(le(4)));
        if (n < 0) fail("LONG4 has a negative length");
        push(PyValue::integer(decode_long(take(static_cast<uint64_t>(n)))));
        break;
      }
      case 'G': {
        need(8);
        uint64_t bits = 0;
        for (int i = 0; i < 8; ++i) bits = (bits << 8) | static_cast<uint8_t>(b_[pos_ + i]);
        pos_ += 8;
        double d;
        std::memcpy(&d, &bits, 8);
        push(PyValue::real(d));
        break;
      }
      case 'S': push(python2_string(decode_repr_string(line()))); break;
      case 'T': {
        int32_t n = static_cast<int32_t>(static_cast<uint32_t>(le(4)));
        if (n < 0) fail("BINSTRING has a negative length");
        push(python2_string(take(static_cast<uint64_t>(n))));
        break;
      }
      case 'U': push(python2_string(take(u8()))); break;
      case 'V': push(PyValue::str(decode_raw_unicode_escape(line()))); break;
      case 'X': push(PyValue::str(take(le(4)))); break;
      case 0x8c: push(PyValue::str(take(u8()))); break;
      case 0x8d: push(PyValue::str(take(le(8)))); break;
      case 'B': push(PyValue::bytes(take(le(4)))); break;
      case 'C': push(PyValue::bytes(take(u8()))); break;
      case 0x8e: push(PyValue::bytes(take(le(8)))); break;
      case 0x96: push(PyValue::bytes(take(le(8)))); break;
      case 'N': push(PyValue()); break;
      case 0x88: push(PyValue::boolean(true)); break;
      case 0x89: push(PyValue::boolean(false)); break;
      case ']': push(make_list()); break;
      case 0x8f: push(make_list()); break;  // EMPTY_SET: sets are read as lists
      case ')': push(make_tuple({})); break;
      case '}': push(make_dict()); break;
      case 'a': {
        PyValue v = pop();
        PyValue& list = top();
        if (list.kind() != PyValue::Kind::List) fail("appends to a " + std::string(list.kind_name()) + ", not a list");
        list.append(std::move(v));
        break;
      }
      case 'e':
      case 0x90: {
        std::vector<PyValue> items = pop_mark();
        PyValue& list = top();
        if (list.kind() != PyValue::Kind::List)
          fail("adds items to a " + std::string(list.kind_name()) + ", not a list or set");
        for (auto& v : items) list.append(std::move(v));
        break;
      }
      case 'l': push(make_list(pop_mark())); break;
      case 0x91: push(make_list(pop_mark())); break;  // FROZENSET
      case 't': push(make_tuple(pop_mark())); break;
      case 0x85:
      case 0x86:
      case 0x87: {
        size_t n = op_ - 0x84u;
        PyValue::Items items(n);
        for (size_t i = n; i-- > 0;) items[i] = pop();
        push(make_tuple(std::move(items)));
        break;
      }
      case 'd': {
        std::vector<PyValue> items = pop_mark();
        if (items.size() % 2 != 0) fail("DICT has an odd number of items");
        PyValue d = make_dict();
        for (size_t i = 0; i < items.size(); i += 2) {
          try {
            d.set(items[i], std::move(items[i + 1]));
          } catch (const Error& e) {
            fail(e.what(), "");
          }
        }
        push(std::move(d));
        break;
      }
      case 's':
      case 'u': {
        std::vector<PyValue> items;
        if (op_ == 's') {
          PyValue v = pop();
          PyValue k = pop();
          items.push_back(std::move(k));
          items.push_back(std::move(v));
        } else {
          items = pop_mark();
          if (items.size() % 2 != 0) fail("SETITEMS has an odd number of items");
        }
        PyValue& d = top();
        if (d.kind() != PyValue::Kind::Dict) fail("sets items of a " + std::string(d.kind_name()) + ", not a dict");
        for (size_t i = 0; i < items.size(); i += 2) {
          try {
            d.set(items[i], std::move(items[i + 1]));
          } catch (const Error& e) {
            fail(e.what(), "");
          }
        }
        break;
      }
      case 'p': {
        std::string s = line();
        int64_t n = text_int(s);
        if (n < 0) fail("PUT to a negative memo index");
        memo_[static_cast<uint64_t>(n)] = top();
        break;
      }
      case 'q': {
        uint64_t n = u8();
        memo_[n] = top();
        break;
      }
      case 'r': {
        uint64_t n = le(4);
        memo_[n] = top();
        break;
      }
      case 0x94: {
        uint64_t n = memo_.size();
        memo_[n] = top();
        break;
      }
      case 'g':
      case 'h':
      case 'j': {
        uint64_t n = 0;
        if (op_ == 'g') {
          int64_t v = text_int(line());
          if (v < 0) fail("GET of a negative memo index");
          n = static_cast<uint64_t>(v);
        } else {
          n = op_ == 'h' ? u8() : le(4);
        }
        auto it = memo_.find(n);
        if (it == memo_.end()) fail("memo has no entry " + std::to_string(n));
        push(it->second);
        break;
      }
      case 'c': {
        std::string module = line();
        std::string name = line();
        push(global(module, name));
        break;
      }
      case 0x93: {
        PyValue name = pop();
        PyValue module = pop();
        if (module.kind() != PyValue::Kind::Str || name.kind() != PyValue::Kind::Str)
          fail("STACK_GLOBAL needs two str, got " + std::string(module.kind_name()) + " and " + name.kind_name());
        push(global(module.as_str(), name.as_str()));
        break;
      }
      case 'R':
      case 0x81: {
        PyValue args = pop();
        PyValue callable = pop();
        const bool global = callable.kind() == PyValue::Kind::Object && callable.object_ptr()->type == Opaque::Type::Global;
        if (op_ == 0x81 && global && callable.object_ptr()->global == kRecordClass) {
          // cls.__new__(cls): an instance of a record class, its state set by BUILD next
          if (args.kind() != PyValue::Kind::Tuple || args.size() != 0)
            refuse("creates a " + callable.object_ptr()->name + " with arguments to __new__");
          push(make_record(callable.object_ptr()->name));
          break;
        }
        if (op_ == 0x81 && !(global && callable.object_ptr()->global == kBytearray))
          refuse("creates an object of a class (NEWOBJ is read only for bytearray and the record classes asked for)");
        push(call(callable, args));
        break;
      }
      case 'b': {
        PyValue state = pop();
        build(top(), state);
        break;
      }
      case 'i':
      case 'o':
      case 0x92: refuse("creates an instance of a class, which runs its code");
      case 0x82:
      case 0x83:
      case 0x84: refuse("asks for an object from the copyreg extension registry");
      case 'P':
      case 'Q': refuse("asks for a persistent object of the program that pickled it");
      case 0x97:
      case 0x98: fail("uses out-of-band buffers", " (pickle it again without buffer_callback)");
      default: fail("is not a pickle opcode");
    }
  }
}

namespace {

// A value's path for error messages, kept short: every reference to a shared value stores one,
// so long keys and deep nests must not multiply into gigabytes.
std::string child_path(const std::string& path, const std::string& sub) {
  constexpr size_t kLongest = 240;
  if (path.size() >= kLongest) return path;  // already cut, ends in "..."
  std::string p = path + (sub.size() > 48 ? sub.substr(0, 44) + "...]" : sub);
  return p.size() <= kLongest ? p : p.substr(0, kLongest - 3) + "...";
}

}  // namespace

void Unpickler::resolve(PyValue& v, const std::string& path, int depth) {
  if (depth > kMaxDepth)
    throw Error(path.substr(0, 200) + "...: nests deeper than " + std::to_string(kMaxDepth) +
                " levels (the pickle is corrupt or hostile)");
  switch (v.kind()) {
    case PyValue::Kind::List:
    case PyValue::Kind::Tuple: {
      auto* s = v.seq_ptr().get();
      int& st = visit_[s];
      if (st == 1) throw Error(path + ": holds itself (a reference cycle is not plain data)");
      v.set_path(path);
      if (st == 2) return;
      st = 1;
      for (size_t i = 0; i < s->items.size(); ++i)
        resolve(s->items[i], child_path(path, "[" + std::to_string(i) + "]"), depth + 1);
      visit_[s] = 2;
      return;
    }
    case PyValue::Kind::Dict: {
      auto* m = v.map_ptr().get();
      int& st = visit_[m];
      if (st == 1) throw Error(path + ": holds itself (a reference cycle is not plain data)");
      v.set_path(path);
      if (st == 2) return;
      st = 1;
      for (auto& [key, value] : m->entries) {
        std::string sub =
            key.kind() == PyValue::Kind::Str ? "['" + key.as_str() + "']" : "[" + std::to_string(key.as_int()) + "]";
        resolve(value, child_path(path, sub), depth + 1);
      }
      visit_[m] = 2;
      return;
    }
    case PyValue::Kind::Object: {
      auto o = v.object_ptr();
      if (o->type == Opaque::Type::Global) throw Error(path + ": is the global " + o->name + ", not data");
      if (o->type == Opaque::Type::Dtype) throw Error(path + ": is a numpy dtype ('" + o->code + "'), not data");
      if (!o->built) throw Error(path + ": is a numpy array that was never given its data (BUILD missing)");
      int& st = visit_[o.get()];
      if (st == 1) throw Error(path + ": holds itself (a reference cycle is not plain data)");
      if (st != 2) {
        st = 1;
        PyValue r = o->value;
        resolve(r, path, depth + 1);
        o->value = r;
        visit_[o.get()] = 2;
      }
      v = o->value;
      v.set_path(path);
      return;
    }
    default: v.set_path(path);
  }
}

// Empties every container the result does not reach (all of them after a failure), so that
// cycles are freed and deep chains are not destroyed by deep recursion.
void Unpickler::break_cycles() {
  auto dropped = [&](const void* p) { return !finished_ || visit_.count(p) == 0; };
  for (auto& s : seqs_)
    if (dropped(s.get())) s->items.clear();
  for (auto& m : maps_)
    if (dropped(m.get())) {
      m->entries.clear();
      m->index.clear();
    }
  for (auto& o : opaques_)
    if (dropped(o.get())) o->value = PyValue();
}

// ---- the pickler -------------------------------------------------------------------------------

class Pickler {
 public:
  std::string out;

  void value(const PyValue& v, int depth) {
    if (depth > kMaxDepth)
      throw Error("pickle: the value nests deeper than " + std::to_string(kMaxDepth) +
                  " levels (does it hold itself?)");
    switch (v.kind()) {
      case PyValue::Kind::None: out += 'N'; break;
      case PyValue::Kind::Bool: out += static_cast<char>(v.as_bool() ? 0x88 : 0x89); break;
      case PyValue::Kind::Int: integer(v.as_int()); break;
      case PyValue::Kind::Float: {
        double d = v.as_float();
        uint64_t bits;
        std::memcpy(&bits, &d, 8);
        out += 'G';
        for (int i = 7; i >= 0; --i) out += static_cast<char>((bits >> (8 * i)) & 0xFF);
        break;
      }
      case PyValue::Kind::Str: text(v.as_str()); break;
      case PyValue::Kind::Bytes: bytes(v.as_bytes()); break;
      case PyValue::Kind::List:
        out += ']';
        if (v.size() > 0) {
          out += '(';
          for (const auto& x : v.items()) value(x, depth + 1);
          out += 'e';
        }
        break;
      case PyValue::Kind::Tuple: tuple(v.items(), depth); break;
      case PyValue::Kind::Dict:
        out += '}';
        if (v.size() > 0) {
          out += '(';
          for (const auto& [k, x] : v.entries()) {
            value(k, depth + 1);
            value(x, depth + 1);
          }
          out += 'u';
        }
        break;
      case PyValue::Kind::Array: array(v.tensor()); break;
      case PyValue::Kind::Scalar: {
        std::string code, order;
        std::string raw = tensor_bytes(v.tensor(), code, order);
        out += "cnumpy.core.multiarray\nscalar\n";
        dtype(code, order, 0);
        bytes(raw);
        out += static_cast<char>(0x86);
        out += 'R';
        break;
      }
      case PyValue::Kind::Object: throw Error(v.path() + ": is a numpy dtype or global, which hoigpt does not pickle");
    }
  }

  // A 0-d numpy object array holding `payload`, as np.save pickles it.
  void object_array(const PyValue& payload) {
    reconstruct_head();
    out += '(';
    integer(1);
    out += ')';
    dtype("O8", "|", 63);
    out += static_cast<char>(0x89);
    out += ']';
    value(payload, 1);
    out += 'a';
    out += 't';
    out += 'b';
  }

  void array(const torch::Tensor& t) {
    std::string code, order;
    std::string raw = tensor_bytes(t, code, order);
    reconstruct_head();
    out += '(';
    integer(1);
    PyValue::Items shape;
    for (int64_t d : t.sizes()) shape.push_back(PyValue::integer(d));
    tuple(shape, 0);
    dtype(code, order, 0);
    out += static_cast<char>(0x89);  // C order
    bytes(raw);
    out += 't';
    out += 'b';
  }

 private:
  void integer(int64_t v) {
    if (v >= 0 && v < 256) {
      out += 'K';
      out += static_cast<char>(v);
    } else if (v >= 0 && v < 65536) {
      out += 'M';
      out += static_cast<char>(v & 0xFF);
      out += static_cast<char>((v >> 8) & 0xFF);
    } else if (v >= INT32_MIN && v <= INT32_MAX) {
      out += 'J';
      uint32_t u = static_cast<uint32_t>(static_cast<int32_t>(v));
      for (int i = 0; i < 4; ++i) out += static_cast<char>((u >> (8 * i)) & 0xFF);
    } else {
      uint64_t u = static_cast<uint64_t>(v);
      unsigned char b[8];
      for (int i = 0; i < 8; ++i) b[i] = static_cast<unsigned char>((u >> (8 * i)) & 0xFF);
      int n = 8;
      while (n > 1 && ((b[n - 1] == 0x00 && !(b[n - 2] & 0x80)) || (b[n - 1] == 0xFF && (b[n - 2] & 0x80)))) --n;
      out += static_cast<char>(0x8a);
      out += static_cast<char>(n);
      for (int i = 0; i < n; ++i) out += static_cast<char>(b[i]);
    }
  }

  void text(const std::string& utf8) {
    out += 'X';
    uint32_t n = static_cast<uint32_t>(utf8.size());
    if (utf8.size() > 0xFFFFFFFFull) throw Error("pickle: a str of 4 GiB or more does not fit protocol 2");
    for (int i = 0; i < 4; ++i) out += static_cast<char>((n >> (8 * i)) & 0xFF);
    out += utf8;
  }

  // Python 3's protocol-2 form of bytes: _codecs.encode(latin-1 text, 'latin1').
  void bytes(const std::string& raw) {
    out += "c_codecs\nencode\n";
    text(latin1_to_utf8(raw));
    text("latin1");
    out += static_cast<char>(0x86);
    out += 'R';
  }

  void tuple(const PyValue::Items& items, int depth) {
    if (items.empty()) {
      out += ')';
      return;
    }
    if (items.size() > 3) out += '(';
    for (const auto& x : items) value(x, depth + 1);
    out += items.size() > 3 ? 't' : static_cast<char>(0x84 + items.size());
  }

  void reconstruct_head() {
    out += "cnumpy.core.multiarray\n_reconstruct\n";
    out += "cnumpy\nndarray\n";
    integer(0);
    out += static_cast<char>(0x85);
    bytes("b");
    out += static_cast<char>(0x87);
    out += 'R';
  }

  // numpy.dtype(code, False, True) with its state (3, order, None, None, None, -1, -1, flags).
  void dtype(const std::string& code, const std::string& order, int flags) {
    out += "cnumpy\ndtype\n";
    text(code);
    out += static_cast<char>(0x89);
    out += static_cast<char>(0x88);
    out += static_cast<char>(0x87);
    out += 'R';
    out += '(';
    integer(3);
    text(order);
    out += "NNN";
    integer(-1);
    integer(-1);
    integer(flags);
    out += 't';
    out += 'b';
  }

  static std::string tensor_bytes(const torch::Tensor& t, std::string& code, std::string& order) {
    std::string descr = numpy_dtype_of(t.scalar_type());
    if (descr.empty())
      throw Error(std::string("pickle: a ") + c10::toString(t.scalar_type()) +
                  " tensor has no numpy dtype; convert it to float32 first");
    order = descr.substr(0, 1);
    code = descr.substr(1);
    at::Tensor c = t.detach().to(at::kCPU).contiguous();
    return std::string(static_cast<const char*>(c.data_ptr()), c.numel() * c.element_size());
  }
};

}  // namespace

// ---- PyValue -----------------------------------------------------------------------------------

PyValue PyValue::boolean(bool v) {
  PyValue p;
  p.kind_ = Kind::Bool;
  p.data_ = v;
  return p;
}
PyValue PyValue::integer(int64_t v) {
  PyValue p;
  p.kind_ = Kind::Int;
  p.data_ = v;
  return p;
}
PyValue PyValue::real(double v) {
  PyValue p;
  p.kind_ = Kind::Float;
  p.data_ = v;
  return p;
}
PyValue PyValue::str(std::string utf8) {
  PyValue p;
  p.kind_ = Kind::Str;
  p.data_ = std::make_shared<const std::string>(std::move(utf8));
  return p;
}
PyValue PyValue::bytes(std::string data) {
  PyValue p;
  p.kind_ = Kind::Bytes;
  p.data_ = std::make_shared<const std::string>(std::move(data));
  return p;
}
PyValue PyValue::list(Items items) {
  PyValue p;
  p.kind_ = Kind::List;
  p.data_ = std::make_shared<Seq>(Seq{std::move(items)});
  return p;
}
PyValue PyValue::tuple(Items items) {
  PyValue p = list(std::move(items));
  p.kind_ = Kind::Tuple;
  return p;
}
PyValue PyValue::dict() {
  PyValue p;
  p.kind_ = Kind::Dict;
  p.data_ = std::make_shared<Map>();
  return p;
}

PyValue PyValue::array(torch::Tensor t, std::string dtype) {
  PyValue p;
  p.kind_ = Kind::Array;
  if (dtype.empty()) dtype = numpy_dtype_of(t.scalar_type());
  p.data_ = NdArray{std::move(t), std::move(dtype)};
  return p;
}
PyValue PyValue::scalar(torch::Tensor t, std::string dtype) {
  PyValue p = array(std::move(t), std::move(dtype));
  p.kind_ = Kind::Scalar;
  return p;
}
PyValue PyValue::object(std::shared_ptr<Opaque> o) {
  PyValue p;
  p.kind_ = Kind::Object;
  p.data_ = std::move(o);
  return p;
}

const char* PyValue::kind_name(Kind k) {
  switch (k) {
    case Kind::None: return "None";
    case Kind::Bool: return "bool";
    case Kind::Int: return "int";
    case Kind::Float: return "float";
    case Kind::Str: return "str";
    case Kind::Bytes: return "bytes";
    case Kind::List: return "list";
    case Kind::Tuple: return "tuple";
    case Kind::Dict: return "dict";
    case Kind::Array: return "numpy array";
    case Kind::Scalar: return "numpy scalar";
    case Kind::Object: return "object";
  }
  return "?";
}

const std::string& PyValue::path() const { return path_.empty() ? kUnnamed : path_; }

void PyValue::wrong_kind(const char* wanted) const {
  throw Error(path() + ": is " + (kind_ == Kind::None ? std::string("None") : std::string("a ") + kind_name()) +
              ", not " + wanted);
}

// A numpy scalar or 0-d array stands for its one element.
bool PyValue::as_bool() const {
  if (kind_ == Kind::Bool) return std::get<bool>(data_);
  if (is_element() && tensor().scalar_type() == at::kBool) return tensor().item<bool>();
  wrong_kind("a bool");
}

int64_t PyValue::as_int() const {
  if (kind_ == Kind::Int) return std::get<int64_t>(data_);
  if (kind_ == Kind::Bool) return std::get<bool>(data_) ? 1 : 0;
  if (is_element() && !at::isFloatingType(tensor().scalar_type())) return tensor().item<int64_t>();
  wrong_kind("an int");
}

double PyValue::as_float() const {
  if (kind_ == Kind::Float) return std::get<double>(data_);
  if (kind_ == Kind::Int) return static_cast<double>(std::get<int64_t>(data_));
  if (is_element() && tensor().scalar_type() != at::kBool) return tensor().item<double>();
  wrong_kind("a float");
}

bool PyValue::is_element() const {
  return kind_ == Kind::Scalar || (kind_ == Kind::Array && std::get<NdArray>(data_).tensor.dim() == 0);
}

const std::string& PyValue::as_str() const {
  if (kind_ != Kind::Str) wrong_kind("a str");
  return *std::get<std::shared_ptr<const std::string>>(data_);
}

const std::string& PyValue::as_bytes() const {
  if (kind_ != Kind::Bytes) wrong_kind("bytes");
  return *std::get<std::shared_ptr<const std::string>>(data_);
}

const NdArray& PyValue::ndarray() const {
  if (kind_ != Kind::Array && kind_ != Kind::Scalar) wrong_kind("a numpy array");
  return std::get<NdArray>(data_);
}
const torch::Tensor& PyValue::tensor() const { return ndarray().tensor; }
const std::string& PyValue::dtype() const { return ndarray().dtype; }

size_t PyValue::size() const {
  if (kind_ == Kind::Dict) return map_ptr()->entries.size();
  return items().size();
}

const PyValue::Items& PyValue::items() const {
  if (kind_ != Kind::List && kind_ != Kind::Tuple) wrong_kind("a list or tuple");
  return std::get<std::shared_ptr<Seq>>(data_)->items;
}

const std::vector<PyValue::Entry>& PyValue::entries() const {
  if (kind_ != Kind::Dict) wrong_kind("a dict");
  return std::get<std::shared_ptr<Map>>(data_)->entries;
}

std::vector<std::string> PyValue::keys() const {
  std::vector<std::string> out;
  for (const auto& e : entries())
    out.push_back(e.first.kind() == Kind::Str ? e.first.as_str() : std::to_string(e.first.as_int()));
  return out;
}

const PyValue& PyValue::item(size_t i) const {
  const auto& it = items();
  if (i >= it.size())
    throw Error(path() + ": has " + std::to_string(it.size()) + " items, so no item " + std::to_string(i));
  return it[i];
}

const PyValue* PyValue::find(const std::string& key) const {
  if (kind_ != Kind::Dict) wrong_kind("a dict");
  const auto& m = *std::get<std::shared_ptr<Map>>(data_);
  auto it = m.index.find("s:" + key);
  return it == m.index.end() ? nullptr : &m.entries[it->second].second;
}

const PyValue* PyValue::find(int64_t key) const {
  if (kind_ != Kind::Dict) wrong_kind("a dict");
  const auto& m = *std::get<std::shared_ptr<Map>>(data_);
  auto it = m.index.find("i:" + std::to_string(key));
  return it == m.index.end() ? nullptr : &m.entries[it->second].second;
}

bool PyValue::has(const std::string& key) const { return find(key) != nullptr; }

const PyValue& PyValue::at(const std::string& key) const {
  if (const PyValue* v = find(key)) return *v;
  std::string names;
  for (const auto& k : keys()) names += (names.empty() ? "" : ", ") + k;
  throw Error(path() + ": has no key '" + key + "' (it has: " + (names.empty() ? std::string("none") : names) + ")");
}

const PyValue& PyValue::at(int64_t key) const {
  if (kind_ == Kind::List || kind_ == Kind::Tuple) {
    if (key < 0) throw Error(path() + ": has no item " + std::to_string(key));
    return item(static_cast<size_t>(key));
  }
  if (const PyValue* v = find(key)) return *v;
  throw Error(path() + ": has no key " + std::to_string(key));
}

void PyValue::append(PyValue v) {
  if (kind_ != Kind::List && kind_ != Kind::Tuple) wrong_kind("a list");
  std::get<std::shared_ptr<Seq>>(data_)->items.push_back(std::move(v));
}

std::string PyValue::key_id(const PyValue& key, const std::string& where) {
  if (key.kind() == Kind::Str) return "s:" + key.as_str();
  if (key.kind() == Kind::Int) return "i:" + std::to_string(key.as_int());
  throw Error(where + ": has a dict key that is " +
              (key.kind() == Kind::None ? std::string("None") : std::string("a ") + key.kind_name()) +
              " (only str and int keys are read)");
}

void PyValue::set(const PyValue& key, PyValue v) {
  if (kind_ != Kind::Dict) wrong_kind("a dict");
  auto& m = *std::get<std::shared_ptr<Map>>(data_);
  std::string id = key_id(key, path());
  auto it = m.index.find(id);
  if (it != m.index.end()) {
    m.entries[it->second].second = std::move(v);
    return;
  }
  m.index.emplace(std::move(id), m.entries.size());
  m.entries.emplace_back(key, std::move(v));
}

const std::shared_ptr<PyValue::Seq>& PyValue::seq_ptr() const {
  if (kind_ != Kind::List && kind_ != Kind::Tuple) wrong_kind("a list or tuple");
  return std::get<std::shared_ptr<Seq>>(data_);
}
const std::shared_ptr<PyValue::Map>& PyValue::map_ptr() const {
  if (kind_ != Kind::Dict) wrong_kind("a dict");
  return std::get<std::shared_ptr<Map>>(data_);
}
const std::shared_ptr<PyValue::Opaque>& PyValue::object_ptr() const {
  if (kind_ != Kind::Object) wrong_kind("an object");
  return std::get<std::shared_ptr<Opaque>>(data_);
}

// ---- entry points ------------------------------------------------------------------------------

PyValue parse_pickle(const std::string& bytes, const std::string& source, const PickleOptions& options) {
  Unpickler u(bytes, source, options);
  return u.run();
}

PyValue parse_pickle(const std::string& bytes, const std::string& source) {
  return parse_pickle(bytes, source, PickleOptions{});
}

PyValue load_pickle(const std::string& path, const PickleOptions& options) {
  return parse_pickle(read_file(path), path, options);
}

PyValue load_pickle(const std::string& path) { return parse_pickle(read_file(path), path); }

std::string serialize_pickle(const PyValue& value) {
  Pickler p;
  p.out = "\x80\x02";
  p.value(value, 0);
  p.out += '.';
  return p.out;
}

std::string serialize_pickle_object_array(const PyValue& value) {
  Pickler p;
  p.out = "\x80\x02";
  p.object_array(value);
  p.out += '.';
  return p.out;
}

void save_pickle(const std::string& path, const PyValue& value) { write_file_atomic(path, serialize_pickle(value)); }

}  // namespace hoi::io

// Python pickles as plain data, for the files the ARCTIC and GRAB releases ship (`.pkl`, the
// pickled payload of object `.npy` arrays): a restricted unpickler that builds values and numpy
// arrays and never runs code, and a protocol-2 writer Python and numpy load back.
// Only numpy's array, dtype and scalar reconstruction (and `_codecs.encode` to latin-1, and
// bytearray) are accepted as globals; any other global or code-running opcode throws hoi::Error
// naming the source, the byte offset and what was asked for (docs/real-data.md).
#pragma once
#include <torch/types.h>

#include <cstdint>
#include <memory>
#include <string>
#include <unordered_map>
#include <utility>
#include <variant>
#include <vector>

namespace hoi::io {

// A numpy array or scalar read from (or to be written to) a file.
struct NdArray {
  torch::Tensor tensor;  // CPU, C-contiguous; uint16/32/64 widened to int64, float16 kept as kHalf
  std::string dtype;     // numpy's dtype string as the file gave it, e.g. "<f4", ">i8", "|b1"
};

// One Python value. Containers are shared like Python references: copying a PyValue that holds a
// list or dict copies the reference, not the items. Accessors throw hoi::Error naming the value's
// path, e.g. "'s01.mano.npy'['right']['pose']: is a list, not a numpy array".
class PyValue {
 public:
  enum class Kind { None, Bool, Int, Float, Str, Bytes, List, Tuple, Dict, Array, Scalar, Object };
  using Items = std::vector<PyValue>;
  using Entry = std::pair<PyValue, PyValue>;
  struct Seq {  // the items of a list or tuple
    Items items;
  };
  struct Map {  // a dict's entries in insertion order, with an index by key
    std::vector<Entry> entries;
    std::unordered_map<std::string, size_t> index;  // key_id(key) -> position in entries
  };
  struct Opaque;  // a numpy dtype, a global or an array still being built (only while unpickling)

  PyValue() = default;  // None
  static PyValue boolean(bool v);
  static PyValue integer(int64_t v);
  static PyValue real(double v);
  static PyValue str(std::string utf8);
  static PyValue bytes(std::string data);
  static PyValue list(Items items = {});
  static PyValue tuple(Items items = {});
  static PyValue dict();
  static PyValue array(torch::Tensor t, std::string dtype = "");   // dtype "" = from the tensor
  static PyValue scalar(torch::Tensor t, std::string dtype = "");  // a 0-d numpy scalar
  static PyValue object(std::shared_ptr<Opaque> o);

  Kind kind() const { return kind_; }
  static const char* kind_name(Kind k);
  const char* kind_name() const { return kind_name(kind_); }
  // Where the value sits, e.g. "'grab.npz/body.npy'['params']['transl']" (set by the readers).
  const std::string& path() const;
  void set_path(std::string p) { path_ = std::move(p); }

  bool is_none() const { return kind_ == Kind::None; }
  bool is_dict() const { return kind_ == Kind::Dict; }
  bool is_array() const { return kind_ == Kind::Array; }

  // The scalar accessors also take a numpy scalar or 0-d array of a fitting dtype.
  bool is_element() const;              // a numpy scalar or 0-d array
  bool as_bool() const;                 // bool
  int64_t as_int() const;               // int or bool (numpy: integer or bool)
  double as_float() const;              // float or int (numpy: float or integer)
  const std::string& as_str() const;    // str (UTF-8)
  const std::string& as_bytes() const;  // bytes (also bytearray)
  const torch::Tensor& tensor() const;  // numpy array or scalar
  const std::string& dtype() const;     // numpy dtype string of an array or scalar
  const NdArray& ndarray() const;       // numpy array or scalar

  size_t size() const;                                // items of a list or tuple, entries of a dict
  const Items& items() const;                         // list or tuple
  const std::vector<Entry>& entries() const;          // dict
  std::vector<std::string> keys() const;              // a dict's str keys in order (int keys as digits)
  const PyValue& item(size_t i) const;                // list or tuple element
  bool has(const std::string& key) const;             // dict has str key
  const PyValue* find(const std::string& key) const;  // nullptr when absent
  const PyValue* find(int64_t key) const;
  const PyValue& at(const std::string& key) const;  // dict str key; names the keys it has when absent
  const PyValue& at(int64_t key) const;             // dict int key, or list / tuple index

  void append(PyValue v);                   // list (or, while building, a tuple)
  void set(const PyValue& key, PyValue v);  // dict; key str or int; replaces in place
  void set(const std::string& key, PyValue v) { set(str(key), std::move(v)); }

  // Internal access for the readers in this module.
  const std::shared_ptr<Seq>& seq_ptr() const;
  const std::shared_ptr<Map>& map_ptr() const;
  const std::shared_ptr<Opaque>& object_ptr() const;
  // The index key of a dict key ("s:" + str or "i:" + digits); throws for other kinds.
  static std::string key_id(const PyValue& key, const std::string& where);

 private:
  [[noreturn]] void wrong_kind(const char* wanted) const;
  Kind kind_ = Kind::None;
  std::variant<std::monostate, bool, int64_t, double, std::shared_ptr<const std::string>, std::shared_ptr<Seq>,
               std::shared_ptr<Map>, NdArray, std::shared_ptr<Opaque>>
      data_;
  std::string path_;
};

// Unpickles `bytes` (protocols 0-5) under the rules above. `source` names the data in errors
// (a file name, or "file.npz/member.npy"). The result holds no Object values: numpy arrays come
// back as Array, 0-d object arrays as their element, n-d object arrays as nested lists.
PyValue parse_pickle(const std::string& bytes, const std::string& source);
// What a caller accepts beyond plain data.
struct PickleOptions {
  // "module.Class" names whose instances are read as data: an instance pickled through
  // copyreg._reconstructor(cls, object, None) (protocols 0-1) or NEWOBJ with no arguments
  // (protocol 2+), then BUILD, becomes a dict of its state (the instance's __dict__, and slots)
  // with "__class__" = the class name. Nothing of the class runs. E.g. MANO's pickles hold
  // chumpy.ch.Ch and scipy.sparse.csc_matrix instances (`hoigpt hand convert-mano`).
  std::vector<std::string> record_classes;
};
PyValue parse_pickle(const std::string& bytes, const std::string& source, const PickleOptions& options);
PyValue load_pickle(const std::string& path, const PickleOptions& options);
// Appends the UTF-8 bytes of code point `cp` (at most U+10FFFF) to `out` (str values are UTF-8).
void append_utf8(std::string& out, uint32_t cp);
PyValue load_pickle(const std::string& path);  // a `.pkl` file

// Pickles `value` in protocol 2 as Python 3 and numpy write it (arrays through
// numpy.core.multiarray._reconstruct, bytes through _codecs.encode), loadable by
// pickle.load with numpy 1.x or 2.x. Object values and bfloat16 arrays are refused.
std::string serialize_pickle(const PyValue& value);
// A 0-d numpy object array holding `value`, pickled the same way (an object `.npy`'s payload).
std::string serialize_pickle_object_array(const PyValue& value);
void save_pickle(const std::string& path, const PyValue& value);  // written atomically

}  // namespace hoi::io

// numpy's `.npy` files (format versions 1.0, 2.0 and 3.0), as the ARCTIC release ships them
// (`*.object.npy` float arrays, `*.mano.npy` pickled dicts): read into PyValue (numeric arrays
// as Array, object arrays through the restricted unpickler), and written back (v1.0).
// Every dtype the releases use is read in any byte order and in C or Fortran order.
#pragma once
#include <torch/types.h>

#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include "hoi/io/pickle.h"

namespace hoi::io {

// A numpy dtype ("<f4", ">u2", "|b1", "<U5", "|S3", "|O") taken apart.
struct NumpyDtype {
  char byte_order = '<';  // '<' little, '>' big ('=' and '|' are read as the machine's order)
  char kind = 'f';        // 'b' bool, 'i' int, 'u' uint, 'f' float, 'U' UTF-32 text, 'S' bytes, 'O' object
  int64_t itemsize = 4;   // bytes per element (a '<U5' element is 20 bytes)
  std::string text;       // the dtype string as given
};

// numpy's dtype string of a tensor type ("<f4", "|b1", ...), or "" for types numpy lacks (bfloat16).
std::string numpy_dtype_of(c10::ScalarType type);

// Parses a dtype string of an `.npy` header ('U' sizes count characters, as numpy writes them).
// Throws hoi::Error naming `source` for dtypes hoigpt does not read (complex, structured, dates).
NumpyDtype parse_numpy_dtype(const std::string& descr, const std::string& source);

// Element bytes of an array of `shape` (C or Fortran order) as a value: numeric dtypes give an
// Array with a C-contiguous tensor (bool, int8-64, uint8, float16/32/64 as themselves; uint16/32/64
// widened to int64, a uint64 above 2^63-1 refused); 'U' / 'S' give str / bytes (nested lists for
// n-d arrays). Object dtypes are not element bytes: the callers unpickle them.
PyValue numpy_array_from_bytes(std::string_view data, const NumpyDtype& dtype, const std::vector<int64_t>& shape,
                               bool fortran_order, const std::string& source);

// The elements of an array of `shape` as nested lists in C order (a 0-d array: its one element),
// element `flat` (counted in the data's C or Fortran order) made by `element(flat)`. Throws
// hoi::Error naming `source` when that would be absurdly many lists (an empty array of huge shape).
PyValue nest_numpy_elements(const std::vector<int64_t>& shape, bool fortran_order,
                            const std::function<PyValue(uint64_t)>& element, const std::string& source);

// The header of an `.npy` file.
struct NpyHeader {
  int version = 1;             // format major version: 1, 2 or 3
  NumpyDtype dtype;            // the 'descr' entry
  bool fortran_order = false;  // the 'fortran_order' entry
  std::vector<int64_t> shape;  // the 'shape' entry; empty for a 0-d array
  size_t data_offset = 0;      // where the element bytes (or the pickle) begin
};
NpyHeader parse_npy_header(const std::string& bytes, const std::string& source);

// A whole `.npy` file: numeric arrays as Array; '|O' arrays (np.save(..., allow_pickle=True))
// as the unpickled payload (a 0-d array holding a dict gives the dict).
PyValue parse_npy(const std::string& bytes, const std::string& source);
PyValue load_npy(const std::string& path);
// A numeric `.npy` file's tensor; throws hoi::Error naming the file when it holds anything else.
torch::Tensor load_npy_tensor(const std::string& path);

// `.npy` v1.0 of a numeric tensor (any device), little-endian, C order: bool, uint8, int8-64,
// float16/32/64 (bfloat16 has no numpy dtype and is refused).
std::string serialize_npy(const torch::Tensor& t);
void save_npy(const std::string& path, const torch::Tensor& t);  // written atomically
// `.npy` v1.0 of a 0-d object array holding `value` pickled (what np.save writes for a dict
// with allow_pickle=True, e.g. ARCTIC's `.mano.npy`); np.load(..., allow_pickle=True) reads it.
std::string serialize_npy_object(const PyValue& value);
void save_npy_object(const std::string& path, const PyValue& value);

}  // namespace hoi::io

// MANO's own model files (MANO_RIGHT.pkl / MANO_LEFT.pkl of the MANO download: Python 2 pickles
// holding numpy arrays, chumpy.ch.Ch arrays and a scipy.sparse J_regressor) converted to the
// arrays ManoHandModel::load reads, without Python: through io's restricted unpickler, which reads
// the chumpy and scipy objects as records of their state and runs nothing (docs/hand-model.md).
#pragma once

#include <torch/types.h>

#include <map>
#include <string>

namespace hoi::hand {

// The nine arrays of a MANO pickle (v_template, shapedirs, posedirs, J_regressor dense,
// weights, kintree_table, f, hands_components, hands_mean): floats as float32, f and
// kintree_table as int64. Throws hoi::Error naming the file and the key when one is missing or
// of an unreadable kind.
std::map<std::string, torch::Tensor> mano_arrays_from_pickle(const std::string& pkl_path);

struct ManoConvertResult {
  std::string side;  // "right" or "left", from where the wrist sits (MANO's right wrist is at +x)
  std::string path;  // the file written
};
// Converts `pkl_path` to `out_dir`/MANO_RIGHT.safetensors or MANO_LEFT.safetensors (by the
// hand's side), checks that ManoHandModel loads it, and writes it atomically.
ManoConvertResult convert_mano_pickle(const std::string& pkl_path, const std::string& out_dir);

}  // namespace hoi::hand

#include "hoi/hand/mano_convert.h"

#include <ATen/ATen.h>

#include <filesystem>

#include "hoi/core/error.h"
#include "hoi/hand/mano_hand.h"
#include "hoi/io/pickle.h"
#include "hoi/io/safetensors.h"

namespace hoi::hand {

namespace fs = std::filesystem;

namespace {

const io::PickleOptions& mano_pickle_options() {
  static const io::PickleOptions o{{"chumpy.ch.Ch", "scipy.sparse.csc.csc_matrix", "scipy.sparse._csc.csc_matrix",
                                    "scipy.sparse.csr.csr_matrix", "scipy.sparse._csr.csr_matrix"}};
  return o;
}

bool is_class(const io::PyValue& v, const std::string& prefix) {
  const auto* c = v.is_dict() ? v.find("__class__") : nullptr;
  return c != nullptr && c->kind() == io::PyValue::Kind::Str && c->as_str().rfind(prefix, 0) == 0;
}

// A scipy.sparse csc / csr matrix's state as a dense tensor.
torch::Tensor densify(const io::PyValue& m, const std::string& where) {
  const auto* shape = m.find("_shape") ? m.find("_shape") : m.find("shape");
  check(shape != nullptr && shape->size() == 2, where + ": the sparse matrix has no 2-d shape");
  const int64_t rows = shape->item(0).as_int(), cols = shape->item(1).as_int();
  check(rows > 0 && cols > 0 && rows <= (int64_t{1} << 26) / cols, where + ": the sparse matrix shape is implausible");
  auto data = m.at("data").tensor().to(torch::kDouble).contiguous();
  auto indices = m.at("indices").tensor().to(torch::kLong).contiguous();
  auto indptr = m.at("indptr").tensor().to(torch::kLong).contiguous();
  const bool csc = m.at("__class__").as_str().find("csc") != std::string::npos;
  const int64_t major = csc ? cols : rows, minor = csc ? rows : cols;
  check(indptr.numel() == major + 1 && data.numel() == indices.numel(),
        where + ": the sparse matrix's indptr / indices / data do not fit its shape");
  auto out = torch::zeros({rows, cols}, torch::kDouble);
  auto o = out.accessor<double, 2>();
  auto d = data.accessor<double, 1>();
  auto ix = indices.accessor<int64_t, 1>();
  auto p = indptr.accessor<int64_t, 1>();
  check(p[0] == 0 && p[major] == data.numel(), where + ": the sparse matrix's indptr does not span its data");
  for (int64_t a = 0; a < major; ++a) {
    check(p[a] <= p[a + 1] && p[a + 1] <= data.numel(),
          where + ": the sparse matrix's indptr decreases or runs past its data");
    for (int64_t k = p[a]; k < p[a + 1]; ++k) {
      check(ix[k] >= 0 && ix[k] < minor, where + ": a sparse index lies outside the matrix");
      (csc ? o[ix[k]][a] : o[a][ix[k]]) += d[k];
    }
  }
  return out;
}

torch::Tensor array_of(const io::PyValue& dict, const std::string& key, const std::string& source) {
  const auto* v = dict.find(key);
  const std::string where = "'" + source + "'['" + key + "']";
  check(v != nullptr, where + " is missing; is this MANO's MANO_RIGHT.pkl or MANO_LEFT.pkl?");
  if (v->is_array()) return v->tensor();
  if (is_class(*v, "chumpy.")) {
    const auto* x = v->find("x");
    check(x != nullptr && x->is_array(), where + ": a chumpy array without its values ('x')");
    return x->tensor();
  }
  if (is_class(*v, "scipy.sparse.")) return densify(*v, where);
  throw Error(where + " is a " + std::string(v->kind_name()) + ", not an array");
}

}  // namespace

std::map<std::string, torch::Tensor> mano_arrays_from_pickle(const std::string& pkl_path) {
  const auto root = io::load_pickle(pkl_path, mano_pickle_options());
  check(root.is_dict(), "'" + pkl_path + "' does not hold a dict; give MANO's MANO_RIGHT.pkl or MANO_LEFT.pkl");
  std::map<std::string, torch::Tensor> out;
  for (const char* key : {"v_template", "shapedirs", "posedirs", "J_regressor", "weights", "hands_components",
                          "hands_mean"})
    out[key] = array_of(root, key, pkl_path).to(torch::kFloat).contiguous();
  for (const char* key : {"kintree_table", "f"}) out[key] = array_of(root, key, pkl_path).to(torch::kLong).contiguous();
  return out;
}

ManoConvertResult convert_mano_pickle(const std::string& pkl_path, const std::string& out_dir) {
  auto arrays = mano_arrays_from_pickle(pkl_path);
  // The side: MANO's right wrist rests at x = +0.096 m, the left one at -0.096.
  const auto& v = arrays.at("v_template");
  const auto& j = arrays.at("J_regressor");
  check(v.dim() == 2 && v.size(1) == 3 && j.dim() == 2 && j.size(1) == v.size(0),
        "'" + pkl_path + "': v_template and J_regressor do not fit together (" + c10::str(v.sizes()) + ", " +
            c10::str(j.sizes()) + ")");
  const float wrist_x = j[0].matmul(v.select(1, 0)).item<float>();
  ManoConvertResult r;
  r.side = wrist_x >= 0 ? "right" : "left";
  fs::create_directories(out_dir);
  r.path = mano_file(out_dir, r.side == "right" ? Side::kRight : Side::kLeft);
  const auto tmp = r.path + ".check";
  io::save_safetensors(tmp, arrays, {{"format", "mano-arrays"}, {"source", fs::path(pkl_path).filename().string()}});
  try {
    ManoHandModel::load(tmp, r.side == "right" ? Side::kRight : Side::kLeft);
  } catch (...) {
    std::error_code ec;
    fs::remove(tmp, ec);
    throw;
  }
  fs::rename(tmp, r.path);
  return r;
}

}  // namespace hoi::hand

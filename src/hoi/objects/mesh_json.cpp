// JSON mesh reading with the checks a hand-edited or truncated file needs.
#include "hoi/objects/mesh_json.h"

#include <nlohmann/json.hpp>

#include <fstream>

#include "hoi/core/error.h"

namespace hoi::objects {

geometry::TriMesh load_json_mesh(const std::string& path) {
  std::ifstream in(path);
  check(in.good(), "cannot open mesh '" + path + "'; run `make setup` to fetch the object assets");
  nlohmann::json j;
  try {
    in >> j;
  } catch (const nlohmann::json::exception& e) {
    throw Error("mesh '" + path + "' is not valid JSON (" + e.what() + "); run `make setup` again");
  }
  const auto fail = [&](const std::string& what) {
    throw Error("mesh '" + path + "': " + what +
                "; expected {\"positions\": [[x,y,z],...], "
                "\"cells\": [[i,j,k],...]} (re-run `make setup`)");
  };
  if (!j.is_object() || !j.contains("positions") || !j.contains("cells")) fail("missing positions or cells");
  const auto& pos = j["positions"];
  const auto& cells = j["cells"];
  if (!pos.is_array() || pos.empty()) fail("positions is not a non-empty array");
  if (!cells.is_array() || cells.empty()) fail("cells is not a non-empty array");
  geometry::TriMesh m;
  m.vertices.reserve(pos.size());
  for (size_t i = 0; i < pos.size(); ++i) {
    const auto& p = pos[i];
    if (!p.is_array() || p.size() != 3 || !p[0].is_number() || !p[1].is_number() || !p[2].is_number())
      fail("positions[" + std::to_string(i) + "] is not three numbers");
    m.vertices.push_back({p[0].get<float>(), p[1].get<float>(), p[2].get<float>()});
  }
  m.faces.reserve(cells.size());
  for (size_t i = 0; i < cells.size(); ++i) {
    const auto& c = cells[i];
    if (!c.is_array() || c.size() != 3 || !c[0].is_number_integer() || !c[1].is_number_integer() ||
        !c[2].is_number_integer())
      fail("cells[" + std::to_string(i) + "] is not three vertex indices");
    m.faces.push_back({c[0].get<int32_t>(), c[1].get<int32_t>(), c[2].get<int32_t>()});
  }
  geometry::validate(m, "mesh '" + path + "'");
  return m;
}

}  // namespace hoi::objects

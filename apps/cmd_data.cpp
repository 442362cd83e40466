// `hoigpt data …`: dataset folders (validation now; synthesis and statistics come with the data
// engine).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <iostream>

#include "apps/cli.h"
#include "hoi/data/dataset.h"
#include "hoi/objects/library.h"

namespace hoi::cli {
namespace {

struct ValidateArgs {
  std::string dir;
  bool json = false;
};

int run_validate(const ValidateArgs& a, const std::set<std::string>& known) {
  auto d = data::Dataset::open(a.dir, known);
  size_t n = d.validate_all();
  std::map<std::string, size_t> splits;
  int64_t frames = 0;
  for (const auto& s : d.sequences()) {
    ++splits[s.split];
    frames += s.n_frames;
  }
  if (a.json) {
    nlohmann::json j = {{"dir", a.dir}, {"sequences", n}, {"frames", frames}, {"splits", splits},
                        {"objects", d.stored_objects()}, {"valid", true}};
    std::cout << j.dump(2) << "\n";
  } else {
    std::cout << a.dir << ": " << n << " sequences, " << frames << " frames, valid\n";
    for (const auto& [k, v] : splits) std::cout << "  " << k << ": " << v << "\n";
  }
  return 0;
}

Register reg([](CLI::App& app, GlobalOptions& g) {
  auto* data = app.add_subcommand("data", "HOI datasets: manifest.jsonl + seq/*.safetensors + objects/");
  data->require_subcommand(1);
  auto a = std::make_shared<ValidateArgs>();
  auto* v = data->add_subcommand("validate", "check a dataset folder: every manifest line and sequence file");
  v->add_option("dir", a->dir, "dataset folder")->required();
  v->add_flag("--json", a->json, "print the summary as JSON");
  v->callback([a, &g] {
    g.action = [a] {
      objects::ObjectLibrary lib;
      return run_validate(*a, std::set<std::string>(lib.names().begin(), lib.names().end()));
    };
  });
});

}  // namespace
}  // namespace hoi::cli

// What the CLI's sub-command files share: global options, the registry of command groups, and a
// runner that turns hoi::Error into a message and a non-zero exit.
#pragma once
#include <functional>
#include <memory>
#include <string>
#include <vector>

namespace CLI {
class App;
}
namespace hoi::dist {
class Communicator;
}

namespace hoi::cli {

struct GlobalOptions {
  int threads = 0;             // 0: all cores
  std::string device = "cpu";  // cpu | cuda
  uint64_t seed = 0;
  std::string assets;           // empty: default asset folder
  std::string hand = "webxr";   // the hand model commands pose sequences with: webxr | mano
  std::string mano;             // --hand mano: folder of MANO_RIGHT/LEFT.safetensors
  std::function<int()> action;  // set by the chosen sub-command
};

using Registrar = std::function<void(CLI::App&, GlobalOptions&)>;
std::vector<Registrar>& registry();

// Registers a command group at static-initialisation time: `static Register r(fn);`.
struct Register {
  explicit Register(Registrar fn) { registry().push_back(std::move(fn)); }
};

// Applies the global options (threads, seed, assets) and runs the chosen action; hoi::Error and
// other exceptions become "hoigpt: error: …" on stderr and exit code 1.
int run_selected(GlobalOptions& global);

// The distributed job this process is a rank of (docs/distributed.md), joined on first use from
// the launcher's variables (torchrun, srun, mpirun, `hoigpt launch`); this process alone without
// them. The trainers take it; rank 0 prepares folders and corpora while the others wait.
std::shared_ptr<dist::Communicator> job(const GlobalOptions& global);

// A CLI11 validator for a folder option whose absence changes what a command does (`lm bench
// --model`, `scaling --model`): an empty value is refused instead of meaning "none".
std::string refuse_empty_path(const std::string& dir);

// `hoigpt data synth` (cmd_synth.cpp), added under the `data` group by cmd_data.cpp.
void register_data_synth(CLI::App& data, GlobalOptions& global);
// `data import …` / `data export …` (cmd_import.cpp).
void register_data_import(CLI::App& data, GlobalOptions& global);

// `hoigpt lm train-spm|tokenize|detokenize` (cmd_lm_text.cpp), added under the `lm` group by cmd_lm.cpp.
void register_lm_text(CLI::App& lm, GlobalOptions& global);

}  // namespace hoi::cli

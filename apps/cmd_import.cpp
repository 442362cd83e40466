// `hoigpt data import arctic` / `hoigpt data export arctic`: captured data sets in and out
// (src/hoi/importers/, docs/real-data.md).
#include <CLI/CLI.hpp>

#include <iostream>
#include <memory>
#include <utility>

#include "apps/cli.h"
#include "hoi/importers/arctic.h"
#include "hoi/importers/grab.h"

namespace hoi::cli {

namespace {
// The warnings, then one line: how many sequences went where, the up axis and the objects.
int print_import(const importers::ImportReport& r, const std::string& out) {
  for (const auto& w : r.warnings) std::cerr << "warning: " << w << "\n";
  std::cout << "imported " << r.sequences << " sequences into " << out << " (up axis " << r.up << "; ";
  const char* sep = "";
  for (const auto& [split, n] : r.splits) std::cout << std::exchange(sep, ", ") << n << " " << split;
  std::cout << "); objects:";
  for (const auto& o : r.objects) std::cout << " " << o;
  std::cout << "\n";
  return 0;
}
}  // namespace

void register_data_import(CLI::App& data, GlobalOptions& g) {
  auto* imp = data.add_subcommand("import", "read a captured data set's release into a dataset folder");
  imp->require_subcommand(1);
  auto a = std::make_shared<importers::ArcticImportOptions>();
  auto* arctic = imp->add_subcommand("arctic", "ARCTIC's MoCap release (raw_seqs/, meta/) -> a dataset folder at 20 fps");
  arctic->add_option("--root", a->root, "the release's data folder (holding raw_seqs/ and meta/)")->required();
  arctic->add_option("--out", a->out, "dataset folder to write")->required();
  arctic->add_option("--mano", a->mano_dir, "folder with MANO_RIGHT/LEFT.safetensors (exact wrists and fingers)");
  arctic->add_option("--subjects", a->subjects, "subject folders to read (s01 s02 …; default: all)");
  arctic->add_option("--split-file", a->split_file,
                     "JSON {\"train\"|\"val\"|\"test\": [\"s05/box_use_01\" or \"s05\", …]} (e.g. "
                     "splits_json/protocol_p1.json); unlisted sequences are train");
  arctic->add_option("--up", a->up, "the release world's up axis: auto, x, y, z, -x, -y or -z")->capture_default_str();
  arctic->add_option("--fps", a->fps, "the release's frame rate")->capture_default_str()->check(CLI::PositiveNumber);
  arctic->add_option("--max-sequences", a->max_sequences, "import at most this many (0 = all)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  arctic->callback([a, &g] {
    g.action = [a] {
      return print_import(importers::import_arctic(*a, std::cerr), a->out);
    };
  });

  auto ga = std::make_shared<importers::GrabImportOptions>();
  auto* grab = imp->add_subcommand("grab", "GRAB's release (grab/sN/*.npz, tools/object_meshes/) -> a dataset folder at 20 fps");
  grab->add_option("--root", ga->root, "the release folder (holding grab/ and tools/)")->required();
  grab->add_option("--out", ga->out, "dataset folder to write")->required();
  grab->add_option("--mano", ga->mano_dir,
                   "folder with MANO_RIGHT/LEFT.safetensors (needed when the files hold PCA hand poses only)");
  grab->add_option("--subjects", ga->subjects, "subject folders to read (s1 s2 …; default: all)");
  grab->add_option("--split-file", ga->split_file,
                   "JSON {\"train\"|\"val\"|\"test\": [\"s1/mug_pass_1\" or \"s1\", …]}; unlisted sequences are train");
  grab->add_option("--up", ga->up, "the release world's up axis: auto, x, y, z, -x, -y or -z")->capture_default_str();
  grab->add_option("--max-sequences", ga->max_sequences, "import at most this many (0 = all)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  grab->callback([ga, &g] {
    g.action = [ga] {
      return print_import(importers::import_grab(*ga, std::cerr), ga->out);
    };
  });

  auto* exp = data.add_subcommand("export", "write a dataset folder in a captured data set's layout");
  exp->require_subcommand(1);
  auto e = std::make_shared<importers::ArcticExportOptions>();
  auto* ea = exp->add_subcommand("arctic", "a dataset -> ARCTIC's layout (raw_seqs/sNN/*.mano.npy, *.object.npy, meta/)");
  ea->add_option("--data", e->data, "dataset folder to read")->required();
  ea->add_option("--out", e->out, "folder to write (raw_seqs/, meta/object_vtemplates/, splits_json/)")->required();
  ea->add_option("--subject", e->subject, "subject folder name")->capture_default_str();
  ea->add_option("--up", e->up, "the written world's up axis: x, y, z, -x, -y or -z")->capture_default_str();
  ea->add_option("--mano", e->mano_dir, "folder with MANO_RIGHT/LEFT.safetensors (trans from J_0, pose less hands_mean)");
  ea->add_option("--ids", e->ids, "sequence ids to write (default: all)");
  ea->callback([e, &g] {
    g.action = [e] {
      const auto r = importers::export_arctic(*e, std::cerr);
      std::cout << "wrote " << r.names.size() << " sequences to " << e->out << "\n";
      return 0;
    };
  });
}

}  // namespace hoi::cli

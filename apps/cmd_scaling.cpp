// `hoigpt scaling`: each stage's cost against its work, as a table and a plot (hoi/tasks/scaling.h).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <iostream>
#include <memory>

#include "apps/cli.h"
#include "hoi/core/error.h"
#include "hoi/render/png.h"
#include "hoi/tasks/scaling.h"

namespace hoi::cli {
namespace {

struct ScalingArgs {
  tasks::ScalingOptions options;
  std::string png;
  bool json = false;
};

int run_scaling(ScalingArgs a, const GlobalOptions& g) {
  a.options.seed = g.seed;
  if (!a.png.empty()) {  // checked before minutes of timing, not after
    const auto parent = std::filesystem::path(a.png).parent_path();
    check(parent.empty() || std::filesystem::is_directory(parent),
          "scaling: --png " + a.png + ": the folder " + parent.string() + " does not exist; create it first");
  }
  const auto r = tasks::run_scaling(a.options);
  if (!a.png.empty()) {
    render::write_png(a.png, tasks::scaling_plot(r));
    std::cerr << "scaling: plot " << a.png << "\n";
  }
  std::cout << (a.json ? r.to_json().dump(2) + "\n" : r.markdown());
  return 0;
}

Register reg([](CLI::App& app, GlobalOptions& g) {
  auto a = std::make_shared<ScalingArgs>();
  auto& o = a->options;
  auto* s = app.add_subcommand("scaling",
                               "cost of each stage against its work: tokenizer step vs window, LM step vs length, "
                               "generation vs seconds (a table and a plot)");
  s->add_option("--data", o.data_dir, "dataset folder whose training split gives the tokenizer windows")->required();
  s->add_option("--tokenizer-preset", o.tokenizer_preset, "tokenizer preset timed (random weights)")
      ->capture_default_str();
  s->add_option("--windows", o.windows, "tokenizer window lengths (frames, multiples of 4)")
      ->delimiter(',')
      ->check(CLI::Range(4, 4096))
      ->capture_default_str();
  s->add_option("--tokenizer-batch", o.tokenizer_batch, "windows per tokenizer step")
      ->check(CLI::Range(1, 4096))
      ->capture_default_str();
  s->add_option("--lm-preset", o.lm_preset, "LM preset timed (random weights)")->capture_default_str();
  s->add_option("--lengths", o.lm_lengths, "LM example lengths in tokens (half source, half target)")
      ->delimiter(',')
      ->check(CLI::Range(2, 16384))
      ->capture_default_str();
  s->add_option("--lm-batch", o.lm_batch, "examples per LM step")->check(CLI::Range(1, 4096))->capture_default_str();
  s->add_option("--steps", o.steps, "timed training steps per size, after one warm-up")
      ->check(CLI::Range(1, 1000))
      ->capture_default_str();
  s->add_option("--model", o.model_dir, "hoigpt model folder for the generation stage (default: no generation)")
      ->check(refuse_empty_path);
  s->add_option("--seconds", o.seconds, "requested generation lengths")
      ->delimiter(',')
      ->check(CLI::Range(0.5, 120.0))
      ->capture_default_str();
  s->add_option("--sentence", o.sentence, "the generation prompt")->capture_default_str();
  s->add_option("--png", a->png, "write the plot here");
  s->add_flag("--json", a->json, "print JSON instead of the Markdown table");
  s->callback([a, &g] { g.action = [a, &g] { return run_scaling(*a, g); }; });
});

}  // namespace
}  // namespace hoi::cli

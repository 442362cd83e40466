#include "hoi/tasks/scaling.h"

#include <ATen/Parallel.h>
#include <torch/torch.h>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <iostream>
#include <optional>
#include <set>

#include "hoi/core/error.h"
#include "hoi/core/stopwatch.h"
#include "hoi/core/parallel.h"
#include "hoi/data/dataset.h"
#include "hoi/lm/bench.h"
#include "hoi/lm/t5.h"
#include "hoi/objects/library.h"
#include "hoi/render/plot.h"
#include "hoi/tasks/hoigpt.h"
#include "hoi/tokenizer/bench.h"
#include "hoi/tokenizer/config.h"
#include "hoi/tokenizer/trainer.h"

namespace hoi::tasks {
namespace {

template <class T>
void check_sizes(const std::vector<T>& sizes, const char* option) {
  check(!sizes.empty(), std::string("scaling: ") + option + " needs at least one size");
  for (const T& s : sizes)
    check(s > 0, std::string("scaling: ") + option + " sizes must be positive, got " + std::to_string(s));
}

std::string fixed(double v, int digits) {
  char buf[64];
  std::snprintf(buf, sizeof buf, "%.*f", digits, v);
  return buf;
}

}  // namespace

double growth_exponent(const std::vector<ScalingPoint>& points) {
  if (points.size() < 2) return 0;
  double mx = 0, my = 0;
  for (const auto& p : points) {
    mx += std::log(p.size);
    my += std::log(p.seconds);
  }
  mx /= static_cast<double>(points.size());
  my /= static_cast<double>(points.size());
  double sxy = 0, sxx = 0;
  for (const auto& p : points) {
    const double dx = std::log(p.size) - mx;
    sxy += dx * (std::log(p.seconds) - my);
    sxx += dx * dx;
  }
  return sxx > 0 ? sxy / sxx : 0;
}

ScalingResult run_scaling(const ScalingOptions& o) {
  check_sizes(o.windows, "--windows");
  check_sizes(o.lm_lengths, "--lengths");
  check(o.steps > 0 && o.tokenizer_batch > 0 && o.lm_batch > 0,
        "scaling: --steps, --tokenizer-batch and --lm-batch must be positive");
  for (int n : o.lm_lengths)
    check(n >= 2, "scaling: an LM length of " + std::to_string(n) + " tokens cannot be split into source and target");
  if (!o.model_dir.empty()) check_sizes(o.seconds, "--seconds");
  // The model folder and both presets are checked before any timing.
  std::optional<HoiGpt> model;
  if (!o.model_dir.empty()) model.emplace(HoiGpt::load(o.model_dir));
  tokenizer::preset(o.tokenizer_preset);
  lm::T5Model lm_model(lm::t5_preset(o.lm_preset));
  ScalingResult out;
  out.threads = compute_threads();

  {  // The tokenizer's training step against its window.
    objects::ObjectLibrary library(objects::dataset_library_options(o.data_dir));
    const std::set<std::string> names(library.names().begin(), library.names().end());
    auto ds = data::Dataset::open(o.data_dir, names);
    auto train = tokenizer::load_split(ds, "train", library);
    ScalingStage st{"tokenizer step", "frames", {}, 0};
    for (int w : o.windows) {
      const auto r = tokenizer::time_training_step(o.tokenizer_preset, w, o.tokenizer_batch, o.steps, o.seed, train);
      st.points.push_back({static_cast<double>(w), r.seconds_per_step});
    }
    st.exponent = growth_exponent(st.points);
    out.stages.push_back(st);
  }
  {  // The LM's training step against the example's length.
    ScalingStage st{"LM step", "tokens", {}, 0};
    for (int n : o.lm_lengths) {
      const auto r =
          lm::time_training_step(*lm_model, o.lm_batch, n / 2, n - n / 2, o.steps, 0, torch::kCPU, o.lm_preset);
      st.points.push_back({static_cast<double>(n), r.seconds_per_step});
    }
    st.exponent = growth_exponent(st.points);
    out.stages.push_back(st);
  }
  if (model) {  // Text → HOI against the requested length, with the folder's decoding.
    TaskOptions t;
    t.do_sample = true;
    t.top_k = 50;
    t.seed = o.seed;
    ScalingStage st{"generation", "seconds", {}, 0};
    for (double s : o.seconds) {
      std::cerr << "scaling: generation of " << s << " s ..." << std::flush;
      const auto t0 = std::chrono::steady_clock::now();
      model->generate(T2HoiRequest{o.sentence, "", s}, t);
      const double wall = seconds_since(t0);
      std::cerr << " " << wall << " s\n";
      st.points.push_back({s, wall});
    }
    st.exponent = growth_exponent(st.points);
    out.stages.push_back(st);
  }
  return out;
}

nlohmann::json ScalingResult::to_json() const {
  nlohmann::json j{{"threads", threads}, {"stages", nlohmann::json::array()}};
  for (const auto& s : stages) {
    nlohmann::json e{{"name", s.name}, {"unit", s.unit}, {"exponent", s.exponent}, {"points", nlohmann::json::array()}};
    for (const auto& p : s.points) e["points"].push_back({{"size", p.size}, {"seconds", p.seconds}});
    j["stages"].push_back(e);
  }
  return j;
}

std::string ScalingResult::markdown() const {
  std::string t =
      "| stage | size | seconds | × the smallest size's | growth exponent |\n| --- | --- | --- | --- | --- |\n";
  for (const auto& s : stages) {
    for (size_t i = 0; i < s.points.size(); ++i) {
      const auto& p = s.points[i];
      t += "| " + (i == 0 ? s.name : std::string()) + " | " + fixed(p.size, 0) + " " + s.unit + " | " +
           fixed(p.seconds, 3) + " | " + fixed(p.seconds / s.points.front().seconds, 2) + " | " +
           (i == 0 ? fixed(s.exponent, 2) : std::string()) + " |\n";
    }
  }
  return t;
}

render::Image scaling_plot(const ScalingResult& r) {
  std::vector<render::Series> series;
  double reach = 0;
  for (const auto& s : r.stages) {
    render::Series line;
    line.name = s.name + " (" + s.unit + ", exponent " + fixed(s.exponent, 2) + ")";
    for (const auto& p : s.points) {
      line.xs.push_back(std::log2(p.size / s.points.front().size));
      line.ys.push_back(std::log2(p.seconds / s.points.front().seconds));
      reach = std::max(reach, line.xs.back());
    }
    series.push_back(line);
  }
  check(reach > 0, "scaling: every stage has one size; give two or more to draw their growth");
  for (double k : {1.0, 2.0}) {
    render::Series ref;
    ref.name = k == 1 ? "linear" : "quadratic";
    ref.xs = {0, reach};
    ref.ys = {0, k * reach};
    ref.color = k == 1 ? render::Rgb{150, 150, 150} : render::Rgb{200, 200, 200};
    series.push_back(ref);
  }
  render::PlotOptions po;
  po.width = 720;
  po.height = 440;
  po.title = "cost against work (" + std::to_string(r.threads) + " thread" + (r.threads == 1 ? "" : "s") + ")";
  po.x_label = "log2 of size / the smallest size";
  po.y_label = "log2 of time / the smallest size's time";
  return render::plot(series, po);
}

}  // namespace hoi::tasks

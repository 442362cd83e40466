#include "hoi/viz/train_plots.h"

#include <filesystem>
#include <set>

#include "hoi/render/png.h"

namespace hoi::viz {

void write_log_plot(const std::string& path, const std::vector<nlohmann::json>& lines,
                    const std::vector<LogCurve>& curves, const render::PlotOptions& options) {
  std::vector<render::Series> series;
  for (const auto& c : curves) {
    render::Series s{c.label, {}, {}, {}};
    for (const auto& l : lines) {
      if (!l.is_object() || !l.contains(c.key) || !l[c.key].is_number() || !l.contains("step")) continue;
      s.xs.push_back(l["step"].get<double>());
      s.ys.push_back(c.scale * l[c.key].get<double>());
    }
    if (series.empty() && s.xs.empty()) return;  // no training loss yet
    if (!s.xs.empty()) series.push_back(std::move(s));
  }
  if (series.empty()) return;
  render::write_png(path, render::plot(series, options));
}

namespace {

std::string loss_png(const std::string& out_dir) { return (std::filesystem::path(out_dir) / "loss.png").string(); }

}  // namespace

train::CheckpointHook tokenizer_loss_plot() {
  return [](const std::string& out_dir, const std::vector<nlohmann::json>& lines) {
    render::PlotOptions o;
    o.title = "tokenizer training";
    o.x_label = "step";
    o.y_label = "loss";
    o.log_y = true;
    write_log_plot(loss_png(out_dir), lines,
                   {{"loss", "train loss"}, {"recon", "train recon"}, {"val_recon", "val recon"}}, o);
  };
}

train::CheckpointHook evaluator_loss_plot() {
  return [](const std::string& out_dir, const std::vector<nlohmann::json>& lines) {
    render::PlotOptions o;
    o.title = "evaluator training";
    o.x_label = "step";
    o.y_label = "InfoNCE loss / 5 x R-Precision top-3";
    // top-3 scaled so both curves share one axis (the loss starts near ln 64 ~ 4.2)
    write_log_plot(loss_png(out_dir), lines, {{"loss", "train loss"}, {"val_top3", "val top-3 x 5", 5.0}}, o);
  };
}

train::CheckpointHook lm_loss_plot() {
  return [](const std::string& out_dir, const std::vector<nlohmann::json>& lines) {
    std::vector<LogCurve> curves{{"loss", "train loss"}, {"val_loss", "val loss"}};
    std::set<std::string> per_task;  // "val_loss_<task>", in name order
    for (const auto& l : lines)
      if (l.is_object())
        for (auto it = l.begin(); it != l.end(); ++it)
          if (it.key().rfind("val_loss_", 0) == 0) per_task.insert(it.key());
    if (per_task.size() > 1)
      for (const auto& k : per_task) curves.push_back({k, "val " + k.substr(9)});
    render::PlotOptions o;
    o.title = "language model training";
    o.x_label = "step";
    o.y_label = "cross-entropy per target token";
    o.log_y = true;
    write_log_plot(loss_png(out_dir), lines, curves, o);
  };
}

}  // namespace hoi::viz

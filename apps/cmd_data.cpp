// `hoigpt data …`: dataset folders: validation, statistics (stats), pictures of one sequence
// (show) and penetration refinement of every sequence (refine); synthesis is in cmd_synth.cpp.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <algorithm>
#include <filesystem>
#include <functional>
#include <iomanip>
#include <iostream>
#include <memory>
#include <mutex>
#include <sstream>

#include "apps/cli.h"
#include "hoi/core/error.h"
#include "hoi/core/parallel.h"
#include "hoi/core/progress.h"
#include "hoi/data/dataset.h"
#include "hoi/data/motion.h"
#include "hoi/hand/hand_model.h"
#include "hoi/hand/hand_subset.h"
#include "hoi/measure/stats.h"
#include "hoi/objects/library.h"
#include "hoi/render/glb_writer.h"
#include "hoi/render/png.h"
#include "hoi/tokenizer/refine.h"
#include "hoi/viz/sequence_view.h"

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
    nlohmann::json j = {
        {"dir", a.dir}, {"sequences", n}, {"frames", frames}, {"splits", splits}, {"objects", d.stored_objects()},
        {"valid", true}};
    std::cout << j.dump(2) << "\n";
  } else {
    std::cout << a.dir << ": " << n << " sequences, " << frames << " frames, valid\n";
    for (const auto& [k, v] : splits) std::cout << "  " << k << ": " << v << "\n";
  }
  return 0;
}

// ---- data stats ---------------------------------------------------------------------------------

struct StatsArgs {
  std::string dir;
  bool json = false;
  int iv_frames = 200;
};

std::string fixed(double v, int digits) {
  std::ostringstream o;
  o << std::fixed << std::setprecision(digits) << v;
  return o.str();
}

std::string where(const measure::FrameRef& r) {
  return r.id.empty() ? "-" : r.id + " frame " + std::to_string(r.frame) + " (" + r.hand + " hand)";
}

// The motion block: each statistic per column, then the range captured data (ARCTIC/GRAB) shows.
void print_motion(const std::vector<std::pair<std::string, const measure::GroupStats*>>& cols) {
  constexpr int kName = 34, kCol = 12;
  std::vector<nlohmann::json> js;
  for (const auto& c : cols) js.push_back(data::to_json(c.second->motion));
  auto row = [&](const std::string& name, const std::function<std::string(const nlohmann::json&)>& cell,
                 const std::string& tail) {
    std::cout << std::left << std::setw(kName) << name << std::right;
    for (const auto& j : js) std::cout << std::setw(kCol) << cell(j);
    std::cout << (tail.empty() ? "" : "   " + tail) << "\n";
  };
  std::cout << "\n" << std::left << std::setw(kName) << "motion" << std::right;
  for (const auto& c : cols) std::cout << std::setw(kCol) << c.first;
  std::cout << "   captured\n";
  auto count = [](const char* key) {
    return [key](const nlohmann::json& j) { return std::to_string(j.at(key).get<int64_t>()); };
  };
  row("  hand speed samples", count("hand_speed_samples"), "");
  for (const auto& r : data::motion_references()) {
    const std::string range = fixed(r.lo, 2) + "-" + fixed(r.hi, 2) + (*r.note ? std::string(" (") + r.note + ")" : "");
    row(
        std::string("  ") + r.label, [&r](const nlohmann::json& j) { return fixed(j.at(r.key).get<double>(), 3); },
        range);
    if (std::string(r.key) == "articulation_range_median_rad")
      row("  articulated sequences", count("articulation_sequences"), "");
    if (std::string(r.key) == "object_bout_median_s") row("  object motion bouts", count("object_bouts"), "");
  }
  row(
      "  length p90 / max (s)",
      [](const nlohmann::json& j) {
        return fixed(j.at("length_p90_s").get<double>(), 1) + "/" + fixed(j.at("length_max_s").get<double>(), 1);
      },
      "");
  row(
      "  share over 20 s / 30 s",
      [](const nlohmann::json& j) {
        return fixed(j.at("share_over_20s").get<double>(), 2) + "/" + fixed(j.at("share_over_30s").get<double>(), 2);
      },
      "");
}

void print_stats(const measure::DatasetStats& s) {
  std::vector<std::pair<std::string, const measure::GroupStats*>> cols = {{"all", &s.all}};
  for (const char* split : {"train", "val", "test"})
    if (s.splits.count(split)) cols.push_back({split, &s.splits.at(split)});
  constexpr int kName = 30, kCol = 12;
  auto row = [&](const std::string& name, const std::function<std::string(const measure::GroupStats&)>& cell) {
    std::cout << std::left << std::setw(kName) << name << std::right;
    for (const auto& c : cols) std::cout << std::setw(kCol) << cell(*c.second);
    std::cout << "\n";
  };
  auto count = [&](const std::map<std::string, int64_t> measure::GroupStats::*field) {
    std::set<std::string> keys;
    for (const auto& c : cols)
      for (const auto& [k, _] : c.second->*field) keys.insert(k);
    for (const auto& k : keys)
      row("  " + k, [&](const measure::GroupStats& g) {
        auto it = (g.*field).find(k);
        return std::to_string(it == (g.*field).end() ? 0 : it->second);
      });
  };
  std::cout << s.dir << ": " << s.all.sequences << " sequences, " << s.all.frames << " frames (" << s.workers
            << " workers, " << fixed(s.seconds, 1) << " s)\n\n";
  std::cout << std::setw(kName) << "";
  for (const auto& c : cols) std::cout << std::setw(kCol) << c.first;
  std::cout << "\n";
  row("sequences", [](const auto& g) { return std::to_string(g.sequences); });
  row("frames", [](const auto& g) { return std::to_string(g.frames); });
  row("length min / mean / max", [](const auto& g) {
    return std::to_string(g.min_frames) + "/" + fixed(double(g.frames) / std::max<int64_t>(1, g.sequences), 0) + "/" +
           std::to_string(g.max_frames);
  });
  std::cout << "length histogram (frames)\n";
  for (int b = 0; b < measure::kLengthBins; ++b) {
    const int lo = b * measure::kLengthBinWidth;
    const std::string name = b + 1 < measure::kLengthBins
                                 ? std::to_string(lo) + "-" + std::to_string(lo + measure::kLengthBinWidth)
                                 : std::to_string(lo) + "+";
    row("  " + name, [b](const auto& g) { return std::to_string(g.length_histogram[b]); });
  }
  std::cout << "actions (spans)\n";
  count(&measure::GroupStats::actions);
  std::cout << "objects (sequences)\n";
  count(&measure::GroupStats::objects);
  row("captions per sequence",
      [](const auto& g) { return fixed(double(g.captions) / std::max<int64_t>(1, g.sequences), 2); });
  row("caption vocabulary (words)", [](const auto& g) { return std::to_string(g.vocabulary); });
  row("penetration mean (mm)", [](const auto& g) { return fixed(g.penetration_mean_mm, 2); });
  row("penetration p99 (mm)", [](const auto& g) { return fixed(g.penetration_p99_mm, 2); });
  row("penetration max (mm)", [](const auto& g) { return fixed(g.penetration_max_mm, 2); });
  row("IV hand-frames (of near)",
      [](const auto& g) { return std::to_string(g.iv_evaluated) + "/" + std::to_string(g.iv_candidates); });
  row("IV mean (cm3)", [](const auto& g) { return fixed(g.iv_mean_cm3, 3); });
  row("IV max (cm3)", [](const auto& g) { return fixed(g.iv_max_cm3, 3); });
  row("contact ratio left", [](const auto& g) { return fixed(g.contact_ratio(hand::Side::kLeft), 3); });
  row("contact ratio right", [](const auto& g) { return fixed(g.contact_ratio(hand::Side::kRight), 3); });
  row("held frames", [](const auto& g) { return std::to_string(g.held_frames); });
  row("slip frames", [](const auto& g) { return std::to_string(g.slip_frames); });
  row("sequences with slip", [](const auto& g) { return std::to_string(g.slip_sequences); });
  row("contact flag != measured L/R", [](const auto& g) {
    return std::to_string(g.contact_flag_disagreements[0]) + "/" + std::to_string(g.contact_flag_disagreements[1]);
  });
  print_motion(cols);
  std::cout << "\ndeepest penetration: " << fixed(s.all.penetration_max_mm, 2) << " mm in "
            << where(s.all.penetration_max_at) << "\n"
            << "largest interpenetration volume: " << fixed(s.all.iv_max_cm3, 3) << " cm3 in " << where(s.all.iv_max_at)
            << "\n";
  if (!s.all.contact_flag_examples.empty()) {
    std::cout << "contact flags disagree with the geometry in " << s.all.contact_flag_disagreeing_sequences
              << " sequence" << (s.all.contact_flag_disagreeing_sequences == 1 ? "" : "s") << ", e.g.";
    for (const auto& id : s.all.contact_flag_examples) std::cout << " " << id;
    std::cout << "\n";
  }
}

int run_stats(const StatsArgs& a, int threads) {
  objects::ObjectLibrary lib(objects::dataset_library_options(a.dir));
  auto d = data::Dataset::open(a.dir, std::set<std::string>(lib.names().begin(), lib.names().end()));
  auto left = hand::load_chosen_hand(hand::Side::kLeft);
  auto right = hand::load_chosen_hand(hand::Side::kRight);
  measure::StatsOptions opt;
  opt.iv_frames = a.iv_frames;
  opt.workers = threads;  // --threads, 0 = every core
  // One progress line per pass on stderr ("data stats measure: 120/6100 (1%) sequences, ..., ETA").
  auto pass_name = std::make_shared<std::string>();
  auto progress = std::make_shared<std::unique_ptr<Progress>>();
  opt.progress = [pass_name, progress](const std::string& pass, size_t, size_t total) {
    if (pass != *pass_name) {
      progress->reset();
      *pass_name = pass;
      *progress = std::make_unique<Progress>("data stats " + pass, static_cast<int64_t>(total), "sequences");
    }
    (*progress)->advance(1);
  };
  auto stats = measure::dataset_stats(d, *left, *right, lib, opt);
  progress->reset();
  if (a.json)
    std::cout << measure::to_json(stats).dump(2) << "\n";
  else
    print_stats(stats);
  return 0;
}

// ---- data show ----------------------------------------------------------------------------------

struct ShowArgs {
  std::string dir, id, png, glb;
  int panels = 6;
};

int run_show(const ShowArgs& a) {
  if (a.png.empty() && a.glb.empty()) throw Error("data show: give --png FILE and/or --glb FILE");
  objects::ObjectLibrary lib(objects::dataset_library_options(a.dir));
  auto d = data::Dataset::open(a.dir, std::set<std::string>(lib.names().begin(), lib.names().end()));
  bool known = false;
  for (const auto& s : d.sequences()) known = known || s.id == a.id;
  if (!known) {
    const size_t n = d.sequences().size();
    std::string some;
    for (size_t i = 0; i < std::min<size_t>(3, n); ++i)
      some += std::string(i ? ", '" : ": '") + d.sequences()[i].id + "'";
    throw Error("dataset '" + a.dir + "' has no sequence '" + a.id + "' (it holds " + std::to_string(n) + some +
                (n > 3 ? ", ..." : "") + "); list every id with: grep -o '\"id\": *\"[^\"]*\"' " + a.dir +
                "/manifest.jsonl");
  }
  const data::SequenceInfo& info = d.info(a.id);
  const data::HoiSequence seq = d.load(a.id);
  if (!lib.contains(seq.object))
    throw Error("sequence '" + a.id + "' is of object '" + seq.object +
                "', which the object library lacks: `data show` draws library objects only");
  auto object = lib.get(seq.object);
  auto left = hand::load_chosen_hand(hand::Side::kLeft);
  auto right = hand::load_chosen_hand(hand::Side::kRight);
  const render::MeshSequence meshes = viz::sequence_meshes(seq, *left, *right, *object);
  if (!a.png.empty()) {
    render::PanelGridOptions opt;
    opt.tile.title = a.id + ": " + (info.captions.empty() ? seq.object : info.captions[0]);
    opt.tile.title_scale = 2;
    opt.render.width = 260;
    opt.render.height = 240;
    render::write_png(a.png, render::render_filmstrip(meshes, a.panels, opt));
    std::cout << "wrote " << a.png << " (" << std::min<int64_t>(a.panels, seq.n_frames()) << " of " << seq.n_frames()
              << " frames)\n";
  }
  if (!a.glb.empty()) {
    render::write_glb(a.glb, meshes);
    std::cout << "wrote " << a.glb << " (" << seq.n_frames() << " frames at " << seq.fps << " fps)\n";
  }
  return 0;
}

// ---- data refine -------------------------------------------------------------------------------

struct RefineArgs {
  std::string dir, out;
  tokenizer::RefineOptions options;
  int workers = 0;
};

// Every sequence of a dataset folder through the decode-time penetration refinement
// (tokenizer/refine.h), written as a new folder: post-processing for motions made elsewhere, and
// the way to measure a refinement setting on generations made without one.
int run_refine(RefineArgs a) {
  namespace fs = std::filesystem;
  check(fs::weakly_canonical(a.dir) != fs::weakly_canonical(a.out),
        "data refine: --out must be a new folder, not the input " + a.dir);
  check(!fs::exists(fs::path(a.out) / "manifest.jsonl"),
        "data refine: " + a.out + " already holds a dataset; give a new --out folder or remove it first");
  objects::ObjectLibrary lib(objects::dataset_library_options(a.dir));
  auto d = data::Dataset::open(a.dir, std::set<std::string>(lib.names().begin(), lib.names().end()));
  hand::HandSubset hands[2];
  for (int s = 0; s < 2; ++s)
    hands[s] = hand::make_hand_subset(*hand::load_chosen_hand(static_cast<hand::Side>(s)), a.options.vertices);
  data::DatasetWriter writer(a.out);
  if (fs::is_directory(fs::path(a.dir) / "objects"))  // imported objects travel with their sequences
    fs::copy(fs::path(a.dir) / "objects", fs::path(a.out) / "objects",
             fs::copy_options::recursive | fs::copy_options::overwrite_existing);
  const auto& infos = d.sequences();
  Progress progress("data refine", static_cast<int64_t>(infos.size()), "sequences");
  std::mutex mu;
  double before = 0, after = 0, sphere_before = 0, sphere_after = 0;
  parallel_for_each(infos.size(), default_workers(a.workers), [&](size_t i) {
    auto seq = d.load(infos[i].id);
    tokenizer::RefineReport rep;
    seq.frames = tokenizer::refine_penetration(seq.frames, *lib.get(seq.object), hands, a.options, &rep);
    writer.add(infos[i], seq, static_cast<int64_t>(i));
    {
      std::lock_guard<std::mutex> lock(mu);
      before = std::max(before, rep.depth_before_mm), after = std::max(after, rep.depth_after_mm);
      sphere_before = std::max(sphere_before, rep.sphere_before_mm);
      sphere_after = std::max(sphere_after, rep.sphere_after_mm);
    }
    progress.advance(1);
  });
  writer.finish();
  std::cout << "data refine: " << infos.size() << " sequences -> " << a.out << "; deepest vertex " << std::fixed
            << std::setprecision(1) << before << " -> " << after << " mm";
  if (a.options.spheres > 0)
    std::cout << ", deepest sphere overlap " << sphere_before << " -> " << sphere_after << " mm";
  std::cout << "\n";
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
      objects::ObjectLibrary lib(objects::dataset_library_options(a->dir));
      return run_validate(*a, std::set<std::string>(lib.names().begin(), lib.names().end()));
    };
  });
  auto sa = std::make_shared<StatsArgs>();
  auto* st =
      data->add_subcommand("stats", "counts, lengths, vocabulary, penetration, volume, contact, slip and motion");
  st->add_option("dir", sa->dir, "dataset folder")->required();
  st->add_flag("--json", sa->json, "print every statistic as JSON");
  st->add_option("--iv-frames", sa->iv_frames, "hand-frames near the object whose interpenetration volume is sampled")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  st->callback([sa, &g] { g.action = [sa, &g] { return run_stats(*sa, g.threads); }; });

  auto sh = std::make_shared<ShowArgs>();
  auto* show = data->add_subcommand("show", "a filmstrip picture and an animated .glb of one sequence");
  show->add_option("dir", sh->dir, "dataset folder")->required();
  show->add_option("id", sh->id, "sequence id (manifest.jsonl)")->required();
  show->add_option("--png", sh->png, "write a filmstrip picture");
  show->add_option("--glb", sh->glb, "write an animated glTF of the whole sequence");
  show->add_option("--panels", sh->panels, "frames in the filmstrip")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  show->callback([sh, &g] { g.action = [sh] { return run_show(*sh); }; });
  auto ra = std::make_shared<RefineArgs>();
  ra->options.steps = 60;  // the shipped tokenizer folders' decode.refine_steps
  auto* rf = data->add_subcommand("refine", "move every sequence's hands out of its object (decode-time refinement)");
  rf->add_option("dir", ra->dir, "dataset folder to read")->required();
  rf->add_option("--out", ra->out, "dataset folder to write")->required();
  rf->add_option("--steps", ra->options.steps, "gradient steps per hand")
      ->capture_default_str()
      ->check(CLI::PositiveNumber);
  rf->add_option("--spheres", ra->options.spheres, "weight of the hand's inscribed spheres (0 = surface vertices only)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  rf->add_option("--keep", ra->options.keep, "weight holding the decoded contact vertices on the surface")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  rf->add_option("--contact", ra->options.contact, "weight keeping a hand-frame decoded in contact in contact")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  rf->add_option("--escape", ra->options.escape_cm,
                 "farthest rigid shift (cm) a deeply cut hand-frame tries before the descent (0 = off)")
      ->capture_default_str()
      ->check(CLI::NonNegativeNumber);
  rf->add_option("--workers", ra->workers, "threads (0 = all cores)")->check(CLI::NonNegativeNumber);
  rf->callback([ra, &g] { g.action = [ra] { return run_refine(*ra); }; });
  register_data_synth(*data, g);
  register_data_import(*data, g);
});

}  // namespace
}  // namespace hoi::cli

#include "hoi/tasks/outputs.h"

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <chrono>
#include <filesystem>
#include <set>
#include <fstream>
#include <iostream>

#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/core/progress.h"
#include "hoi/hand/hand_model.h"
#include "hoi/objects/library.h"
#include "hoi/render/glb_writer.h"
#include "hoi/render/mesh_sequence.h"
#include "hoi/render/panel_grid.h"
#include "hoi/render/png.h"
#include "hoi/tokenizer/tokenizer.h"
#include "hoi/viz/sequence_view.h"

namespace hoi::tasks {

namespace fs = std::filesystem;

void write_sequences(const std::string& dir, const std::vector<std::pair<data::SequenceInfo, data::HoiSequence>>& seqs,
                     const std::string& objects_from) {
  check(!seqs.empty(), "write_sequences: nothing to write to " + dir);
  check(!fs::exists(fs::path(dir) / "manifest.jsonl"),
        dir + " already holds a dataset (manifest.jsonl); give a new --out folder or delete it");
  data::DatasetWriter w(dir);
  for (size_t i = 0; i < seqs.size(); ++i) w.add(seqs[i].first, seqs[i].second, static_cast<int64_t>(i));
  w.finish();
  if (objects_from.empty()) return;
  const objects::ObjectLibrary lib(objects::dataset_library_options(objects_from));
  std::set<std::string> copied;
  for (const auto& [info, seq] : seqs) {
    const auto file = lib.user_file(seq.object);
    if (file.empty() || !copied.insert(seq.object).second) continue;
    fs::create_directories(fs::path(dir) / "objects");
    fs::copy_file(file, fs::path(dir) / "objects" / fs::path(file).filename(), fs::copy_options::overwrite_existing);
  }
}

void write_views(const std::vector<data::HoiSequence>& seqs, const std::vector<std::string>& titles,
                 const std::string& png, const std::string& glb, int panels, const std::string& objects_from) {
  if (png.empty() && glb.empty()) return;
  check(!seqs.empty(), "write_views: no sequences");
  objects::ObjectLibrary lib(objects::dataset_library_options(objects_from));
  auto left = hand::load_chosen_hand(hand::Side::kLeft);
  auto right = hand::load_chosen_hand(hand::Side::kRight);
  std::vector<render::Image> strips;
  for (size_t i = 0; i < seqs.size(); ++i) {
    const auto meshes = viz::sequence_meshes(seqs[i], *left, *right, *lib.get(seqs[i].object));
    if (i == 0 && !glb.empty()) render::write_glb(glb, meshes);
    if (png.empty()) break;
    render::PanelGridOptions opt;
    opt.tile.title = i < titles.size() ? titles[i] : seqs[i].object;
    opt.tile.title_scale = 2;
    opt.render.width = 260;
    opt.render.height = 240;
    strips.push_back(render::render_filmstrip(meshes, panels, opt));
  }
  if (!png.empty()) {
    render::TileOptions one_column;
    one_column.columns = 1;
    render::write_png(png, strips.size() == 1 ? strips.front() : render::tile_images(strips, {}, one_column));
  }
}

nlohmann::json eval_generate(const HoiGpt& model, const TaskCorpus& test, const EvalGenerateOptions& o,
                             const std::string& out) {
  check(o.samples >= 1 && o.batch >= 1, "eval generate: --samples and --batch must be at least 1");
  check(!fs::exists(fs::path(out) / "manifest.jsonl") && !(o.task == Task::kHoiToText && fs::exists(out)),
        out + " already exists; give a new --out");
  const auto t0 = std::chrono::steady_clock::now();
  std::vector<const TaskSequence*> todo;
  for (const auto& s : test.sequences)
    if (o.max_sequences <= 0 || static_cast<int64_t>(todo.size()) < o.max_sequences) todo.push_back(&s);
  const auto& ex = model.examples();
  const int64_t fpc = model.tokenizer().frames_per_code();
  const std::string list = o.task == Task::kTextToHoi ? "t2hoi_length" : task_name(o.task);
  const auto templates = o.held_out_templates ? ex.templates().held_out(list) : ex.templates().seen(list);
  check(!templates.empty(), "eval generate: no templates in list '" + list + "'");
  std::vector<std::pair<data::SequenceInfo, data::HoiSequence>> motions;
  std::string text_lines;
  int64_t length_ok = 0, generated = 0;
  Progress progress("eval generate " + task_name(o.task), static_cast<int64_t>(todo.size()), "sequences");
  for (size_t b0 = 0; b0 < todo.size(); b0 += static_cast<size_t>(o.batch)) {
    std::vector<const TaskSequence*> batch(
        todo.begin() + static_cast<std::ptrdiff_t>(b0),
        todo.begin() + static_cast<std::ptrdiff_t>(std::min(todo.size(), b0 + o.batch)));
    TaskOptions d = o.decode;
    d.samples = o.samples;
    d.seed = o.decode.seed + b0;
    d.templ = templates[(b0 / static_cast<size_t>(o.batch)) % templates.size()];
    if (o.task == Task::kHoiToText) {
      auto caps = model.caption_codes(batch, d);
      for (size_t i = 0; i < batch.size(); ++i)
        text_lines += nlohmann::json{{"id", batch[i]->info.id}, {"text", caps[i].front()}}.dump() + "\n";
      progress.advance(static_cast<int64_t>(batch.size()));
      continue;
    }
    std::vector<std::vector<torch::Tensor>> codes;
    if (o.task == Task::kTextToHoi) {
      std::vector<HoiGpt::StreamRequest> reqs;
      for (const auto* s : batch) {
        PromptFields f = ex.fields_of(s->info);
        f.caption = s->info.captions.empty() ? s->info.object : s->info.captions.front();
        reqs.push_back({ex.prompt(d.templ, f), {s->windows(), {}}, f.caption, s->info.object});
      }
      codes = model.generate_streams(reqs, d);
    } else {
      codes = model.complete_codes(o.task, batch, d);
    }
    for (size_t i = 0; i < batch.size(); ++i) {
      const auto& info = batch[i]->info;
      for (size_t k = 0; k < codes[i].size(); ++k) {
        const auto& c = codes[i][k];
        ++generated;
        length_ok += std::llabs(c.size(0) * fpc - info.n_frames) < fpc ? 1 : 0;
        data::SequenceInfo gi = info;
        gi.id = o.samples > 1 ? info.id + "__" + std::to_string(k) : info.id;
        gi.extra["source"] = "hoigpt:" + task_name(o.task);
        motions.emplace_back(gi, model.tokenizer().decode(c, info.object, info.n_frames));
      }
    }
    progress.advance(static_cast<int64_t>(batch.size()));
  }
  if (o.task == Task::kHoiToText) {
    if (fs::path(out).has_parent_path()) fs::create_directories(fs::path(out).parent_path());
    hoi::write_file_atomic(out, text_lines);
  } else {
    write_sequences(out, motions, model.dir());
  }
  const double seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  nlohmann::json j{{"task", task_name(o.task)},
                   {"sequences", todo.size()},
                   {"samples", o.samples},
                   {"invalid_streams", 0},
                   {"seconds", seconds}};
  if (o.task != Task::kHoiToText)
    j["length_within_one_window"] = generated ? static_cast<double>(length_ok) / generated : 0.0;
  return j;
}

}  // namespace hoi::tasks

// `hoigpt eval …`: the text–HOI evaluator every §4.3 metric is read through — train it, and
// write a split's text and motion embeddings for the metrics. Flags map onto hoi/eval/*.h.
#include <CLI/CLI.hpp>

#include <filesystem>
#include <iostream>
#include <optional>

#include "apps/cli.h"
#include "hoi/core/error.h"
#include "hoi/core/files.h"
#include "hoi/dist/communicator.h"
#include "hoi/eval/evaluator.h"
#include "hoi/eval/evaluator_train.h"
#include "hoi/eval/metrics.h"
#include "hoi/eval/protocol.h"
#include "hoi/hand/hand_model.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/library.h"
#include "hoi/tasks/completion.h"
#include "hoi/tasks/corpus.h"
#include "hoi/tasks/hoigpt.h"
#include "hoi/tasks/outputs.h"
#include "hoi/tokenizer/tokenizer.h"
#include "hoi/viz/train_plots.h"

namespace hoi::cli {
namespace {

struct TrainArgs {
  std::string data, out;
  eval::EvaluatorTrainConfig train;
  int workers = 0, stop_after = 0;
  bool resume = false;
};

int run_train(TrainArgs a, const GlobalOptions& g) {
  a.train.seed = g.seed;
  eval::EvaluatorTrainOptions o;
  o.data_dir = a.data;
  o.out_dir = a.out;
  o.resume = a.resume;
  o.workers = a.workers;
  o.stop_after = a.stop_after;
  o.on_checkpoint = viz::evaluator_loss_plot();
  o.comm = job(g);
  auto r = eval::train_evaluator(eval::EvaluatorConfig{}, a.train, o);
  if (!o.comm->main()) return 0;
  const auto& v = r.validation;
  std::cout << "eval train-evaluator: " << r.steps << " steps, last loss " << r.last_loss << "; " << r.split;
  if (v.batches > 0)
    std::cout << " R-Precision top-1 " << v.top[0] << " top-2 " << v.top[1] << " top-3 " << v.top[2] << ", MM-Dist "
              << v.mm_dist;
  else
    std::cout << " R-Precision not scored (fewer than 32 sequences)";
  std::cout << "; evaluator folder " << a.out << "\n";
  return 0;
}

struct EmbedArgs {
  std::string ckpt, data, split = "test", out;
  int workers = 0;
};

int run_embed(const EmbedArgs& a) {
  auto ev = eval::Evaluator::load(a.ckpt);
  auto dataset = data::Dataset::open(a.data, objects::dataset_object_names(a.data));
  auto e = eval::embed_split(ev, dataset, a.split, a.workers);
  eval::save_split_embeddings(a.out, e, {{"evaluator", a.ckpt}, {"data", a.data}, {"split", a.split}});
  std::cout << "eval embed: " << e.motion.size(0) << " motions and " << e.text.size(0) << " captions of '" << a.split
            << "' embedded in " << ev.dim() << " dimensions; " << a.out << "\n";
  return 0;
}

data::Dataset open_dataset(const std::string& dir) { return data::Dataset::open(dir, objects::dataset_object_names(dir)); }

struct ProtocolArgs {
  std::string data, generated, evaluator = "models/evaluator-small", name = "generated", markdown;
  eval::MotionProtocolOptions options;
  bool json = false;
};

// Prints the result (JSON or the Markdown row) and appends the row to --markdown when given.
int report(const ProtocolArgs& a, const nlohmann::json& j, const std::string& table) {
  if (!a.markdown.empty()) {
    std::string old = std::filesystem::exists(a.markdown) ? hoi::read_file(a.markdown) : "";
    hoi::write_file_atomic(a.markdown,
                           old.empty() ? table : old + table.substr(table.find('\n', table.find('\n') + 1) + 1));
  }
  std::cout << (a.json ? j.dump(2) + "\n" : table);
  return 0;
}

int run_motion(ProtocolArgs a, const GlobalOptions& g) {
  a.options.seed = g.seed;
  auto ev = eval::Evaluator::load(a.evaluator);
  auto j = eval::evaluate_motion(ev, open_dataset(a.data), open_dataset(a.generated), a.options).to_json();
  j["name"] = a.name;
  return report(a, j, eval::motion_table({{a.name, j}}));
}

int run_text(ProtocolArgs a, const GlobalOptions& g) {
  a.options.seed = g.seed;
  auto ev = eval::Evaluator::load(a.evaluator);
  auto j = eval::evaluate_text(ev, open_dataset(a.data), eval::load_generated_text(a.generated), a.options).to_json();
  j["name"] = a.name;
  return report(a, j, eval::text_table({{a.name, j}}));
}

struct BaselineArgs {
  std::string data, kind = "real", out, split = "test", task = "t2hoi", evaluator = "models/evaluator-small";
  double sigma = 0.1;
  bool text = false;
};

int run_baseline(const BaselineArgs& a, const GlobalOptions& g) {
  auto ds = open_dataset(a.data);
  const auto task = tasks::task_from_name(a.task);
  if (task == tasks::Task::kPredict || task == tasks::Task::kInterpolate) {
    tasks::write_completion_baseline(ds, task, a.kind, a.out, a.split);
    std::cout << "eval baseline: " << a.kind << " " << a.task << " for the " << a.split << " split of " << a.data
              << " -> " << a.out << "\n";
    return 0;
  }
  check(task == tasks::Task::kTextToHoi || task == tasks::Task::kHoiToText,
        "eval baseline: --task " + a.task + " has no baselines (t2hoi, hoi2t with --text, predict, interpolate)");
  if (a.text) {
    std::optional<eval::Evaluator> ev;
    if (a.kind == "nearest") ev.emplace(eval::Evaluator::load(a.evaluator));
    eval::write_text_baseline(ds, a.kind, a.out, a.split, g.seed, ev ? &*ev : nullptr);
  } else
    eval::write_motion_baseline(ds, a.kind, a.sigma, a.out, a.split, g.seed);
  std::cout << "eval baseline: " << a.kind << (a.text ? " captions" : " motion") << " for the " << a.split
            << " split of " << a.data << " -> " << a.out << "\n";
  return 0;
}

struct CompleteArgs {
  std::string data, generated, task = "predict", split = "test", name = "generated", markdown;
  bool json = false;
};

// Table 2's columns for one completion result.
std::string completion_table(const std::string& name, const nlohmann::json& j) {
  auto cell = [&](const char* key) {
    if (!j.contains(key)) return std::string("–");
    return eval::format_interval({j[key]["mean"].get<double>(), j[key]["ci95"].get<double>(), 2}, 1);
  };
  return "| method | ADE mm ↓ | FDE mm ↓ | object mm ↓ | object deg ↓ |\n| --- | --- | --- | --- | --- |\n| " + name +
         " | " + cell("ade_mm") + " | " + cell("fde_mm") + " | " + cell("object_translation_mm") + " | " +
         cell("object_rotation_deg") + " |\n";
}

int run_complete(const CompleteArgs& a) {
  const auto task = tasks::task_from_name(a.task);
  auto left = hand::load_chosen_hand(hand::Side::kLeft);
  auto right = hand::load_chosen_hand(hand::Side::kRight);
  auto j = tasks::evaluate_completion(open_dataset(a.data), open_dataset(a.generated), task, *left, *right, a.split);
  j["name"] = a.name;
  ProtocolArgs p;
  p.markdown = a.markdown;
  p.json = a.json;
  return report(p, j, completion_table(a.name, j));
}

void add_protocol_options(CLI::App* c, ProtocolArgs& a, const char* generated_help) {
  c->add_option("--data", a.data, "dataset folder with the real split")->required();
  c->add_option("--generated", a.generated, generated_help)->required();
  c->add_option("--evaluator", a.evaluator, "evaluator folder")->capture_default_str();
  c->add_option("--split", a.options.split, "real split the generations answer")->capture_default_str();
  c->add_option("--batch", a.options.batch, "R-Precision batch size (the protocol's 32; smaller only for tiny sets)")
      ->capture_default_str();
  c->add_option("--repeats", a.options.repeats, "repeats with seeds seed … seed+repeats-1 (mean ± 95% interval)")
      ->capture_default_str();
  c->add_option("--name", a.name, "row name in the table")->capture_default_str();
  c->add_option("--markdown", a.markdown, "append the table row to this Markdown file");
  c->add_flag("--json", a.json, "print JSON instead of the table row");
}

struct GenerateArgs {
  std::string model = "models/hoigpt-small", data, out, task = "t2hoi", corpus;
  tasks::EvalGenerateOptions options;
  int workers = 0;
  bool sample = false, greedy = false;  // neither: motion tasks sample, captions are greedy
  GenerateArgs() { options.decode.top_k = 50; }
};

int run_generate(GenerateArgs a, const GlobalOptions& g) {
  a.options.task = tasks::task_from_name(a.task);
  a.options.decode.seed = g.seed;
  // Motion is sampled and captions are greedy unless told otherwise (docs/hoigpt.md, Decoding).
  a.options.decode.do_sample = !a.greedy && (a.sample || a.options.task != tasks::Task::kHoiToText);
  auto model =
      tasks::HoiGpt::load(a.model, g.device == "cuda" ? torch::Device(torch::kCUDA) : torch::Device(torch::kCPU));
  auto ds = data::Dataset::open(a.data, objects::dataset_object_names(a.data));
  model.tokenizer().use_objects_of(a.data);
  const auto corpus = a.corpus.empty() ? tasks::default_corpus_dir(a.data, model.tokenizer_dir()) : a.corpus;
  auto test = tasks::cached_task_corpus(corpus, "test", model.tokenizer(), model.tokenizer_dir(), ds, a.workers);
  auto summary = tasks::eval_generate(model, test, a.options, a.out);
  std::cout << summary.dump() << "\n";
  return 0;
}

Register reg([](CLI::App& app, GlobalOptions& g) {
  auto* ev = app.add_subcommand("eval", "the paper's evaluation (§4.3): the text-HOI evaluator and its embeddings");
  ev->require_subcommand(1);

  auto ta = std::make_shared<TrainArgs>();
  auto* tr =
      ev->add_subcommand("train-evaluator", "train the text-HOI evaluator contrastively on a dataset's training split");
  tr->add_option("--data", ta->data, "dataset folder (hoigpt data synth)")->required();
  tr->add_option("--out", ta->out, "evaluator folder to write (config.json, model.safetensors, log.jsonl, loss.png)")
      ->required();
  tr->add_option("--steps", ta->train.steps, "optimisation steps")->capture_default_str();
  tr->add_option("--batch", ta->train.batch, "caption-motion pairs per step and process (negatives from all)")
      ->capture_default_str();
  tr->add_option("--lr", ta->train.lr, "peak learning rate (AdamW, warm-up then cosine)")->capture_default_str();
  tr->add_option("--temperature", ta->train.temperature, "InfoNCE temperature on cosine similarity")
      ->capture_default_str();
  tr->add_option("--val-every", ta->train.val_every, "validation interval in steps")->capture_default_str();
  tr->add_option("--save-every", ta->train.save_every, "checkpoint interval in steps")->capture_default_str();
  tr->add_option("--log-every", ta->train.log_every, "log interval in steps")->capture_default_str();
  tr->add_option("--workers", ta->workers, "data-loading threads (0 = all cores)")->capture_default_str();
  tr->add_option("--stop-after", ta->stop_after, "checkpoint and stop after N steps of this run (resume later)");
  tr->add_flag("--resume", ta->resume,
               "continue the run in --out where its last checkpoint left it (--steps may change)");
  tr->callback([ta, &g] { g.action = [ta, &g] { return run_train(*ta, g); }; });

  auto ea = std::make_shared<EmbedArgs>();
  auto* em = ev->add_subcommand("embed", "text and motion embeddings of a dataset split, for the metrics");
  em->add_option("--ckpt", ea->ckpt, "evaluator folder (hoigpt eval train-evaluator)")->required();
  em->add_option("--data", ea->data, "dataset folder")->required();
  em->add_option("--split", ea->split, "split to embed")->capture_default_str();
  em->add_option("--out", ea->out, "safetensors file: motion [N, 512], text [M, 512], text_offsets [N+1]")->required();
  em->add_option("--workers", ea->workers, "data-loading threads (0 = all cores)")->capture_default_str();
  em->callback([ea, &g] { g.action = [ea] { return run_embed(*ea); }; });

  auto mo = std::make_shared<ProtocolArgs>();
  auto* cm = ev->add_subcommand(
      "motion", "generated motion against a split: FID, Diversity, R-Precision, MM-Dist, MModality, IV (Table 1)");
  add_protocol_options(cm, *mo, "generated dataset folder (ids <test id> or <test id>__<k>)");
  cm->add_option("--iv-sequences", mo->options.iv_sequences,
                 "generated sequences whose interpenetration volume is measured (0 = none)")
      ->capture_default_str();
  cm->add_option("--iv-frames", mo->options.iv_frames, "frames per sequence for the volume")->capture_default_str();
  cm->callback([mo, &g] { g.action = [mo, &g] { return run_motion(*mo, g); }; });

  auto te = std::make_shared<ProtocolArgs>();
  auto* ct = ev->add_subcommand(
      "text", "generated captions against a split's motion: R-Precision top-1/2/3, MM-Dist (Table 4)");
  add_protocol_options(ct, *te, "JSON lines {\"id\": TEST_ID, \"text\": CAPTION}");
  ct->callback([te, &g] { g.action = [te, &g] { return run_text(*te, g); }; });

  auto ge = std::make_shared<GenerateArgs>();
  auto* cg = ev->add_subcommand(
      "generate", "answer the whole test split with a hoigpt model, in the layout eval motion / eval text read");
  cg->add_option("--model", ge->model, "hoigpt model folder")->capture_default_str();
  cg->add_option("--data", ge->data, "dataset folder")->required();
  cg->add_option("--task", ge->task, "t2hoi | hoi2t | predict | interpolate | handgen")->capture_default_str();
  cg->add_option("--out", ge->out, "generated folder (motion tasks) or JSON-lines file (hoi2t)")->required();
  cg->add_option("--samples", ge->options.samples, "generations per test sequence (>= 2 for MultiModality; sampled)")
      ->capture_default_str();
  cg->add_option("--batch", ge->options.batch, "test sequences per generation batch")->capture_default_str();
  cg->add_option("--max-sequences", ge->options.max_sequences, "answer only the first N test sequences (0 = all)")
      ->capture_default_str();
  cg->add_flag("--held-out-templates", ge->options.held_out_templates,
               "prompts from the held-out fifth of the templates");
  auto* sample_flag = cg->add_flag("--sample", ge->sample, "sample (the default for the motion tasks)");
  cg->add_flag("--greedy", ge->greedy, "take the most likely token (the default for hoi2t)")->excludes(sample_flag);
  cg->add_option("--temperature", ge->options.decode.temperature, "sampling temperature")->capture_default_str();
  cg->add_option("--top-k", ge->options.decode.top_k, "sampling: keep the k most likely tokens (0 = all)")
      ->capture_default_str();
  cg->add_option("--guidance", ge->options.decode.guidance,
                 "t2hoi: classifier-free guidance scale against the null prompt (1 = off; needs a model trained "
                 "with --null-prompt-prob; default: the model folder's \"guidance\", else 1)")
      ->check(CLI::Range(0.0, 100.0))
      ->default_str("the model's");
  cg->add_option("--rerank", ge->options.decode.rerank,
                 "t2hoi and hoi2t: keep the best of K sampled candidates per output, by the model's own "
                 "likelihood of the other side (t2hoi: of the caption given the motion, default the model folder's "
                 "\"rerank\", else 1; hoi2t: of the motion given the caption, default 1 = off)")
      ->check(CLI::Range(1, tasks::kMaxRerank))
      ->default_str("the model's");
  cg->add_flag("--raw-captions", ge->options.decode.raw_captions,
               "hoi2t: keep the LM's words as they are (default: a mention of another library object becomes the "
               "sequence's object)");
  cg->add_option("--corpus", ge->corpus,
                 "LM corpus folder of the test split (default: under DATA/lm-corpus, built when missing)");
  cg->add_option("--workers", ge->workers, "threads for building the corpus")->capture_default_str();
  cg->callback([ge, &g] { g.action = [ge, &g] { return run_generate(*ge, g); }; });

  auto ca = std::make_shared<CompleteArgs>();
  auto* cc = ev->add_subcommand(
      "complete", "completions against a split on the frames the task produced: ADE, FDE, object error (Table 2)");
  cc->add_option("--data", ca->data, "dataset folder with the real split")->required();
  cc->add_option("--generated", ca->generated,
                 "generated dataset folder (ids <test id> or <test id>__<k>, the real lengths)")
      ->required();
  cc->add_option("--task", ca->task, "predict | interpolate | handgen")->capture_default_str();
  cc->add_option("--split", ca->split, "real split the completions answer")->capture_default_str();
  cc->add_option("--name", ca->name, "row name in the table")->capture_default_str();
  cc->add_option("--markdown", ca->markdown, "append the table row to this Markdown file");
  cc->add_flag("--json", ca->json, "print JSON instead of the table row");
  cc->callback([ca, &g] { g.action = [ca] { return run_complete(*ca); }; });

  auto ba = std::make_shared<BaselineArgs>();
  auto* cb =
      ev->add_subcommand("baseline",
                         "write baseline generations: real, random, retrieval, noise (motion), real, random (--text), "
                         "hold, velocity (--task predict), linear (--task interpolate)");
  cb->add_option("--data", ba->data, "dataset folder")->required();
  cb->add_option("--task", ba->task, "t2hoi | predict | interpolate")->capture_default_str();
  cb->add_option("--kind", ba->kind,
                 "real | random | retrieval | noise | mean; --text: real | random | nearest; hold | velocity "
                 "(predict); linear (interpolate)")
      ->capture_default_str();
  cb->add_option("--sigma", ba->sigma, "noise: standard deviations of each feature")->capture_default_str();
  cb->add_option("--split", ba->split, "split to answer")->capture_default_str();
  cb->add_option("--out", ba->out, "generated folder (motion) or JSON-lines file (--text)")->required();
  cb->add_flag("--text", ba->text, "captions instead of motion");
  cb->add_option("--evaluator", ba->evaluator, "evaluator folder (the nearest-caption baseline)")
      ->capture_default_str();
  cb->callback([ba, &g] { g.action = [ba, &g] { return run_baseline(*ba, g); }; });
});

}  // namespace
}  // namespace hoi::cli

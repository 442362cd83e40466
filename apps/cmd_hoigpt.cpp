// The HOIGPT commands: `train` (both stages), `corpus`, `generate` (text → HOI), `caption`,
// `complete` (prediction, interpolation) and `handgen`. Flags map onto hoi/tasks/*.h.
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <iomanip>
#include <iostream>

#include "apps/cli.h"
#include "hoi/core/error.h"
#include "hoi/core/json_file.h"
#include "hoi/data/dataset.h"
#include "hoi/dist/communicator.h"
#include "hoi/dist/environment.h"
#include "hoi/io/safetensors.h"
#include "hoi/objects/library.h"
#include "hoi/tasks/hoigpt.h"
#include "hoi/tasks/model_folder.h"
#include "hoi/tasks/outputs.h"
#include "hoi/tasks/trainer.h"
#include "hoi/tokenizer/tokenizer.h"
#include "hoi/viz/train_plots.h"

namespace hoi::cli {
namespace {

namespace fs = std::filesystem;

torch::Device device_of(const GlobalOptions& g) {
  return g.device == "cuda" ? torch::Device(torch::kCUDA) : torch::Device(torch::kCPU);
}

data::Dataset open_dataset(const std::string& dir) {
  return data::Dataset::open(dir, objects::dataset_object_names(dir));
}

// Decoding flags every task command shares. Motion is sampled by default (temperature 1, the 50
// most likely tokens: what MotionGPT and Hugging Face's generate do for motion), captions take the
// most likely token (docs/hoigpt.md, Decoding).
void add_decoding(CLI::App* c, tasks::TaskOptions& o, bool motion) {
  o.do_sample = motion;
  o.top_k = 50;
  c->add_option("--samples", o.samples, "outputs per input (more than one are sampled)")->capture_default_str();
  c->add_flag("--sample,!--greedy", o.do_sample,
              motion ? "sample (the default; --greedy takes the most likely token)"
                     : "sample instead of taking the most likely token (--greedy, the default)");
  c->add_option("--temperature", o.temperature, "sampling temperature")->capture_default_str();
  c->add_option("--top-k", o.top_k, "sampling: keep the k most likely tokens (0 = all)")->capture_default_str();
  c->add_option("--top-p", o.top_p, "sampling: nucleus probability mass (1 = all)")->capture_default_str();
  c->add_option("--num-beams", o.num_beams, "beam search width")->capture_default_str();
  c->add_option("--template", o.templ, "prompt template (default: the model's first seen template of the task)");
}

void add_guidance(CLI::App* c, tasks::TaskOptions& o) {
  c->add_option("--guidance", o.guidance,
                "classifier-free guidance scale against the null prompt (1 = off; the model must have been "
                "trained with --null-prompt-prob; default: the model folder's \"guidance\", else 1)")
      ->check(CLI::Range(0.0, 100.0))
      ->default_str("the model's");
  c->add_option("--rerank", o.rerank,
                "keep the best of K sampled candidates per output, by the model's own caption likelihood of the "
                "sentence (1 = off; default: the model folder's \"rerank\", else 1)")
      ->check(CLI::Range(1, tasks::kMaxRerank))
      ->default_str("the model's");
}

// ---- corpus ---------------------------------------------------------------------------------

struct CorpusArgs {
  std::string data, tokenizer, out, splits = "train,test";
  int workers = 0;
};

int run_corpus(const CorpusArgs& a) {
  auto ds = open_dataset(a.data);
  tokenizer::Tokenizer tok = tokenizer::Tokenizer::load(a.tokenizer);
  tok.use_objects_of(a.data);
  auto search = tok.search();
  search.sweeps = 0;  // the corpus uses nearest codes (docs/hoigpt.md)
  tok.set_search(search);
  const auto out = a.out.empty() ? tasks::default_corpus_dir(a.data, a.tokenizer) : a.out;
  std::stringstream ss(a.splits);
  for (std::string split; std::getline(ss, split, ',');) {
    auto c = tasks::cached_task_corpus(out, split, tok, a.tokenizer, ds, a.workers);
    std::cout << "corpus: " << split << " " << c.size() << " sequences -> " << out << "\n";
  }
  return 0;
}

// ---- train ----------------------------------------------------------------------------------

struct TrainArgs {
  std::string data, tokenizer, out, init, lm = "small", corpus, mixture, code_embeddings = "random";
  int spm_vocab = 256, workers = 0;
  double dropout = -1;
  bool resume = false;
  tasks::LmTrainOptions o;
};

// A model folder prepared by `train` (its config says step 0) that no training step has changed.
bool never_trained(const fs::path& config) {
  try {
    const auto j = read_json_file(config.string());
    return j.is_object() && j.contains("lm_start") && j.contains("steps") && j["steps"].is_number_integer() &&
           j["steps"].get<int64_t>() == 0;
  } catch (const Error&) {
    return false;
  }
}

int run_train(TrainArgs a, const GlobalOptions& g) {
  a.o.comm = job(g);
  const auto& comm = *a.o.comm;
  a.o.device = device_of(g);
  if (a.o.device.is_cuda() && comm.world_size() > 1)
    a.o.device = torch::Device(torch::kCUDA, static_cast<int8_t>(dist::read_environment().local_rank));
  a.o.data = a.data;
  if (!a.mixture.empty()) a.o.mixture = tasks::Mixture::from_json_text(a.mixture, "--mixture");
  a.o.validate();
  auto ds = open_dataset(a.data);
  tokenizer::Tokenizer tok = tokenizer::Tokenizer::load(a.tokenizer);
  tok.use_objects_of(a.data);
  auto search = tok.search();
  search.sweeps = 0;
  tok.set_search(search);
  const auto corpus = a.corpus.empty() ? tasks::default_corpus_dir(a.data, a.tokenizer) : a.corpus;
  // Rank 0 encodes the corpora and prepares the folder; the other ranks then read them.
  if (!comm.main()) a.o.comm->barrier();
  auto train = tasks::cached_task_corpus(corpus, "train", tok, a.tokenizer, ds, a.workers);
  auto val = tasks::cached_task_corpus(corpus, "test", tok, a.tokenizer, ds, a.workers);
  if (!a.resume && comm.main()) {
    // A folder this command prepared that never saved a training state (a kill came first) is made again.
    const auto config = fs::path(a.out) / "config.json";
    if (fs::exists(config) && !fs::exists(fs::path(a.out) / "train_state.safetensors") && never_trained(config)) {
      std::cerr << "train: " << a.out << " was prepared but never trained; preparing it again\n";
      fs::remove_all(a.out);
    }
    check(!fs::exists(config), a.out + " already holds a model; continue it with --resume or give a new --out");
    tasks::prepare_model_folder(a.out, a.tokenizer, a.init.empty() ? a.lm : a.init, train, a.spm_vocab, g.seed,
                                a.code_embeddings == "codebook", a.dropout);
    // The data's imported objects travel with the model, so that generate knows them.
    const objects::ObjectLibrary lib(objects::dataset_library_options(a.data));
    for (const auto& name : lib.names())
      if (const auto file = lib.user_file(name); !file.empty()) {
        fs::create_directories(fs::path(a.out) / "objects");
        fs::copy_file(file, fs::path(a.out) / "objects" / fs::path(file).filename(),
                      fs::copy_options::overwrite_existing);
      }
  }
  if (comm.main()) a.o.comm->barrier();
  a.o.on_checkpoint = viz::lm_loss_plot();
  auto r = tasks::train_lm(a.out, train, val, a.o, a.resume);
  if (comm.main())
    std::cout << "train: " << a.o.stage << " reached step " << r.steps << ", last loss " << r.last_loss
              << "; model folder " << a.out << "\n";
  return 0;
}

// ---- generate -------------------------------------------------------------------------------

struct GenerateArgs {
  std::string model = "models/hoigpt-small", out, png, glb;
  std::vector<std::string> texts;
  tasks::T2HoiRequest request;
  tasks::TaskOptions o;
};

int run_generate(GenerateArgs a, const GlobalOptions& g) {
  check(!a.texts.empty(), "give a sentence, e.g. hoigpt generate \"The right hand picks up the mug.\" --out DIR");
  auto model = tasks::HoiGpt::load(a.model, device_of(g));
  a.o.seed = g.seed;
  std::vector<std::pair<data::SequenceInfo, data::HoiSequence>> seqs;
  std::vector<data::HoiSequence> views;
  std::vector<std::string> titles;
  for (size_t t = 0; t < a.texts.size(); ++t) {
    auto req = a.request;
    req.text = a.texts[t];
    std::vector<std::vector<int64_t>> joins;
    auto out = model.generate(req, a.o, &joins);
    for (size_t k = 0; k < out.size(); ++k) {
      if (!joins[k].empty()) {
        const auto r = tasks::measure_joins(out[k], joins[k]);
        std::cout << "  " << r.joins << " join(s): largest velocity change at a seam " << std::setprecision(3)
                  << r.max_jump << " m/s per frame; 99th percentile inside the chunks " << r.p99_inside
                  << ", inside the cross-fades " << r.p99_fade << "\n";
      }
      data::SequenceInfo info;
      char id[32];
      std::snprintf(id, sizeof id, "gen_%03zu", seqs.size());
      info.id = id;
      info.split = "test";
      info.captions = {req.text};
      info.extra["source"] = "hoigpt:t2hoi";
      info.extra["model"] = a.model;
      std::cout << info.id << ": " << out[k].object << ", " << out[k].n_frames() << " frames (" << std::fixed
                << std::setprecision(2) << out[k].n_frames() / out[k].fps << " s): " << req.text << "\n";
      titles.push_back(info.id + ": " + req.text);
      views.push_back(out[k]);
      seqs.emplace_back(info, std::move(out[k]));
    }
  }
  tasks::write_sequences(a.out, seqs, model.dir());
  tasks::write_views(views, titles, a.png, a.glb, 6, model.dir());
  std::cout << "generate: " << seqs.size() << " sequence(s) -> " << a.out << (a.png.empty() ? "" : ", " + a.png)
            << (a.glb.empty() ? "" : ", " + a.glb) << "\n";
  return 0;
}

// ---- caption / complete / handgen -----------------------------------------------------------

struct SequenceArgs {
  std::string model = "models/hoigpt-small", data, id, out, png, glb;
  bool predict = false, interpolate = false;
  tasks::TaskOptions o;
};

std::pair<data::SequenceInfo, data::HoiSequence> load_one(const SequenceArgs& a) {
  auto ds = open_dataset(a.data);
  const auto& info = ds.info(a.id);
  return {info, ds.load(a.id)};
}

int run_caption(SequenceArgs a, const GlobalOptions& g) {
  auto model = tasks::HoiGpt::load(a.model, device_of(g));
  a.o.seed = g.seed;
  auto [info, seq] = load_one(a);
  auto caps = model.caption(seq, a.o);
  for (const auto& c : caps) std::cout << c << "\n";
  if (!info.captions.empty()) std::cout << "(the data set's caption: " << info.captions.front() << ")\n";
  return 0;
}

int run_complete(SequenceArgs a, tasks::Task task, const GlobalOptions& g) {
  check(!a.out.empty(), "give --out DIR for the completed sequences");
  auto model = tasks::HoiGpt::load(a.model, device_of(g));
  a.o.seed = g.seed;
  auto [info, seq] = load_one(a);
  auto out = model.complete(task, seq, a.o);
  std::vector<std::pair<data::SequenceInfo, data::HoiSequence>> seqs;
  std::vector<std::string> titles{a.id + " (given)"};
  std::vector<data::HoiSequence> views{seq};
  for (size_t k = 0; k < out.size(); ++k) {
    data::SequenceInfo gi = info;
    gi.id = out.size() > 1 ? info.id + "__" + std::to_string(k) : info.id;
    gi.extra["source"] = "hoigpt:" + tasks::task_name(task);
    titles.push_back(gi.id + " (" + tasks::task_name(task) + ")");
    views.push_back(out[k]);
    seqs.emplace_back(gi, std::move(out[k]));
  }
  tasks::write_sequences(a.out, seqs, a.data);
  tasks::write_views(views, titles, a.png, a.glb.empty() ? "" : a.glb, 6, a.data);
  std::cout << tasks::task_name(task) << ": " << seqs.size() << " sequence(s) of " << seq.n_frames() << " frames -> "
            << a.out << "\n";
  return 0;
}

struct ExportArgs {
  std::string model, out, dtype = "bfloat16";
  double guidance = -1;
  int rerank = -1;
};

int run_export(const ExportArgs& a) {
  check(a.dtype == "bfloat16" || a.dtype == "float32", "--dtype '" + a.dtype + "': use bfloat16 or float32");
  tasks::export_model(a.model, a.out, a.dtype == "bfloat16" ? torch::kBFloat16 : torch::kFloat, a.guidance, a.rerank);
  std::cout << "export: " << a.model << " -> " << a.out << " (LM weights in " << a.dtype << ")\n";
  return 0;
}

}  // namespace

static Register reg([](CLI::App& app, GlobalOptions& g) {
  auto cor = std::make_shared<CorpusArgs>();
  auto* cc =
      app.add_subcommand("corpus", "encode a dataset's splits once for the language model (both stages read it)");
  cc->add_option("--data", cor->data, "dataset folder")->required();
  cc->add_option("--tokenizer", cor->tokenizer, "HOI tokenizer folder")->required();
  cc->add_option("--out", cor->out, "corpus folder (default: DATA/lm-corpus/<tokenizer digest>)");
  cc->add_option("--splits", cor->splits, "splits to encode")->capture_default_str();
  cc->add_option("--workers", cor->workers, "threads (0 = all cores)")->capture_default_str();
  cc->callback([cor, &g] { g.action = [cor] { return run_corpus(*cor); }; });

  auto tr = std::make_shared<TrainArgs>();
  auto* ct = app.add_subcommand(
      "train", "train HOIGPT's language model: --stage pretrain (span corruption) or instruct (the five tasks)");
  ct->add_option("--data", tr->data, "dataset folder")->required();
  ct->add_option("--tokenizer", tr->tokenizer, "HOI tokenizer folder (e.g. models/tokenizer-small)")->required();
  ct->add_option("--out", tr->out,
                 "model folder to write (config.json, tokenizer/, lm/, templates.json, log.jsonl, loss.png)")
      ->required();
  ct->add_option("--stage", tr->o.stage, "pretrain or instruct")
      ->check(CLI::IsMember({"pretrain", "instruct"}))
      ->capture_default_str();
  ct->add_option("--init", tr->init, "start from this hoigpt model folder (e.g. the pretrain stage's)");
  ct->add_option("--lm", tr->lm, "without --init: an LM preset (tiny, mini, small, base) or a Hugging Face T5 folder")
      ->capture_default_str();
  ct->add_option("--code-embeddings", tr->code_embeddings,
                 "with a preset: random, or codebook (HOI code rows start from the tokenizer's codebooks)")
      ->check(CLI::IsMember({"random", "codebook"}))
      ->capture_default_str();
  ct->add_option("--dropout", tr->dropout,
                 "the LM's dropout rate for this training (lm/config.json dropout_rate; default: the start's)")
      ->check(CLI::Range(0.0, 0.99))
      ->default_str("the start's");
  ct->add_option("--spm-vocab", tr->spm_vocab, "with a preset: SentencePiece pieces trained on the captions")
      ->capture_default_str();
  ct->add_option("--corpus", tr->corpus,
                 "corpus folder (default: DATA/lm-corpus/<tokenizer digest>, built when missing)");
  ct->add_option("--steps", tr->o.steps, "optimizer steps in all")->capture_default_str();
  ct->add_option("--batch", tr->o.batch, "examples per step and process (docs/distributed.md)")->capture_default_str();
  ct->add_option("--lr", tr->o.lr, "peak learning rate")->capture_default_str();
  ct->add_option("--warmup", tr->o.warmup, "warm-up steps")->capture_default_str();
  ct->add_option("--min-lr-ratio", tr->o.min_lr_ratio, "cosine floor, of --lr")->capture_default_str();
  ct->add_option("--clip", tr->o.clip, "gradient-norm clip (0 = off)")->capture_default_str();
  ct->add_option("--weight-decay", tr->o.weight_decay, "AdamW decoupled weight decay (matrices only)")
      ->capture_default_str();
  ct->add_option("--loss-per", tr->o.loss_per,
                 "token: one token mean over the batch; example: every example weighs the same")
      ->capture_default_str();
  ct->add_option("--decoder-noise", tr->o.decoder_noise,
                 "share of teacher-forced HOI code inputs replaced by random codes (T2M-GPT's corruption)")
      ->capture_default_str();
  ct->add_flag("--task-batches", tr->o.task_batches,
               "every batch holds one task drawn from the mixture (default: each example draws its own)");
  ct->add_option("--val-examples", tr->o.val_examples, "validation examples per task kind")->capture_default_str();
  ct->add_option("--val-rprecision", tr->o.val_rprecision, "test sequences for the validation's R-Precision (0 = off)")
      ->capture_default_str();
  ct->add_option("--length-prob", tr->o.examples.length_prob, "share of text->HOI prompts that state the length")
      ->capture_default_str();
  ct->add_option("--null-prompt-prob", tr->o.examples.null_prompt_prob,
                 "share of text->HOI examples trained on the null prompt, so that generation can be guided")
      ->capture_default_str();
  ct->add_option("--noise-density", tr->o.examples.spans.noise_density, "span corruption: masked share of tokens")
      ->capture_default_str();
  ct->add_option("--mean-span", tr->o.examples.spans.mean_span, "span corruption: mean span length")
      ->capture_default_str();
  ct->add_option("--mixture", tr->mixture, "task mixture as JSON, e.g. {\"t2hoi\": 0.5, \"hoi2t\": 0.5}");
  ct->add_option("--evaluator", tr->o.evaluator, "evaluator folder for the validation's text->HOI R-Precision");
  ct->add_option("--val-every", tr->o.val_every, "steps per validation")->capture_default_str();
  ct->add_option("--save-every", tr->o.save_every, "steps per checkpoint")->capture_default_str();
  ct->add_option("--log-every", tr->o.log_every, "steps per log line")->capture_default_str();
  ct->add_option("--stop-after", tr->o.stop_after,
                 "stop with a checkpoint after this many steps of this run (0 = run to the end)")
      ->capture_default_str();
  ct->add_option("--workers", tr->workers, "threads for building the corpus")->capture_default_str();
  ct->add_flag("--resume", tr->resume, "continue the run in --out exactly from its last checkpoint");
  ct->callback([tr, &g] {
    tr->o.seed = g.seed;
    g.action = [tr, &g] { return run_train(*tr, g); };
  });

  auto ex = std::make_shared<ExportArgs>();
  auto* ce = app.add_subcommand("export",
                                "copy a trained model folder for shipping: LM weights in bfloat16, no training state");
  ce->add_option("--model", ex->model, "trained hoigpt model folder")->required();
  ce->add_option("--out", ex->out, "folder to write")->required();
  ce->add_option("--dtype", ex->dtype, "bfloat16 or float32")->capture_default_str();
  ce->add_option("--guidance", ex->guidance,
                 "the exported folder's text -> HOI guidance scale (config.json \"guidance\"; default: the source's)")
      ->check(CLI::Range(0.0, 100.0))
      ->default_str("the source's");
  ce->add_option("--rerank", ex->rerank,
                 "the exported folder's text -> HOI candidates per output (config.json \"rerank\"; default: the "
                 "source's)")
      ->check(CLI::Range(1, tasks::kMaxRerank))
      ->default_str("the source's");
  ce->callback([ex, &g] { g.action = [ex] { return run_export(*ex); }; });

  auto ge = std::make_shared<GenerateArgs>();
  auto* cg = app.add_subcommand("generate", "text -> HOI: an interaction from a sentence, written as a dataset folder");
  cg->add_option("text", ge->texts, "sentence(s), each naming an object of the library")->required();
  cg->add_option("--model", ge->model, "hoigpt model folder")->capture_default_str();
  cg->add_option("--out", ge->out, "dataset folder to write")->required();
  cg->add_option("--seconds", ge->request.seconds,
                 "length in seconds (0 = the model decides; beyond 9.8 s by continuation)")
      ->capture_default_str();
  cg->add_option("--object", ge->request.object, "object library name (default: the object the sentence names)");
  cg->add_option("--png", ge->png, "filmstrip picture of the results");
  cg->add_option("--glb", ge->glb, "animated glTF of the first result");
  add_decoding(cg, ge->o, true);
  add_guidance(cg, ge->o);
  cg->callback([ge, &g] { g.action = [ge, &g] { return run_generate(*ge, g); }; });

  auto ca = std::make_shared<SequenceArgs>();
  auto* cc2 = app.add_subcommand("caption", "HOI -> text: describe a sequence of a dataset");
  cc2->add_option("--model", ca->model, "hoigpt model folder")->capture_default_str();
  cc2->add_option("--data", ca->data, "dataset folder")->required();
  cc2->add_option("id", ca->id, "sequence id")->required();
  add_decoding(cc2, ca->o, false);
  cc2->add_option("--rerank", ca->o.rerank,
                  "keep the best of K sampled captions, by the model's own likelihood of the motion given each (1 = "
                  "off)")
      ->check(CLI::Range(1, tasks::kMaxRerank))
      ->default_str("1");
  cc2->add_flag("--raw-captions", ca->o.raw_captions,
                "print the LM's words as they are (default: a mention of another library object becomes the "
                "sequence's object)");
  cc2->callback([ca, &g] { g.action = [ca, &g] { return run_caption(*ca, g); }; });

  auto co = std::make_shared<SequenceArgs>();
  auto* cm = app.add_subcommand(
      "complete", "prediction (--predict: the first fifth given) or in-betweening (--interpolate: 25-75% hidden)");
  cm->add_option("--model", co->model, "hoigpt model folder")->capture_default_str();
  cm->add_option("--data", co->data, "dataset folder")->required();
  cm->add_option("id", co->id, "sequence id")->required();
  cm->add_option("--out", co->out, "dataset folder to write")->required();
  cm->add_option("--png", co->png, "filmstrip: the given sequence, then the completions");
  cm->add_option("--glb", co->glb, "animated glTF of the given sequence");
  auto* fp = cm->add_flag("--predict", co->predict, "generate the rest from the first fifth");
  auto* fi = cm->add_flag("--interpolate", co->interpolate, "fill in frames 25%-75%");
  fp->excludes(fi);
  add_decoding(cm, co->o, true);
  cm->callback([co, &g] {
    check(co->predict || co->interpolate, "complete: give --predict or --interpolate");
    g.action = [co, &g] {
      return run_complete(*co, co->predict ? tasks::Task::kPredict : tasks::Task::kInterpolate, g);
    };
  });

  auto hg = std::make_shared<SequenceArgs>();
  auto* ch = app.add_subcommand("handgen", "hands for the object motion of a sequence");
  ch->add_option("--model", hg->model, "hoigpt model folder")->capture_default_str();
  ch->add_option("--data", hg->data, "dataset folder")->required();
  ch->add_option("id", hg->id, "sequence id")->required();
  ch->add_option("--out", hg->out, "dataset folder to write")->required();
  ch->add_option("--png", hg->png, "filmstrip: the given sequence, then the generated hands");
  ch->add_option("--glb", hg->glb, "animated glTF of the given sequence");
  add_decoding(ch, hg->o, true);
  ch->callback([hg, &g] { g.action = [hg, &g] { return run_complete(*hg, tasks::Task::kHandGen, g); }; });
});

}  // namespace hoi::cli

#include "hoi/lm/generate.h"

#include <ATen/ATen.h>
#include <torch/utils.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <random>

#include "hoi/core/error.h"

namespace hoi::lm {

namespace {
constexpr double kNegInf = -std::numeric_limits<double>::infinity();
}

void GenerationOptions::validate() const {
  check(max_new_tokens >= 1, "--max-new-tokens must be at least 1, got " + std::to_string(max_new_tokens));
  check(min_new_tokens >= 0 && min_new_tokens <= max_new_tokens,
        "--min-new-tokens must lie between 0 and --max-new-tokens, got " + std::to_string(min_new_tokens));
  check(temperature > 0 && std::isfinite(temperature), "--temperature must be positive");
  check(top_k >= 0, "--top-k must be 0 (off) or positive");
  check(top_p > 0 && top_p <= 1, "--top-p must lie in (0, 1]");
  check(num_beams >= 1, "--num-beams must be at least 1");
  check(num_return_sequences >= 1, "--num-return-sequences must be at least 1");
  check(std::isfinite(length_penalty), "--length-penalty must be finite");
  check(std::isfinite(guidance) && guidance >= 0, "--guidance must be 0 or more (1 = off)");
  check(guidance == 1.0 || !unconditional.empty(),
        "guidance needs the unconditional prompt; this model names none (train it with --null-prompt-prob)");
  check(guidance == 1.0 || num_beams == 1, "--guidance with --num-beams > 1 is not supported; use one beam");
  check(!(do_sample && num_beams > 1),
        "--sample with --num-beams > 1 is not supported: sample with one beam, or search without --sample");
  if (num_beams > 1)
    check(num_return_sequences <= num_beams, "--num-return-sequences (" + std::to_string(num_return_sequences) +
                                                 ") cannot exceed --num-beams (" + std::to_string(num_beams) + ")");
  else
    check(do_sample || num_return_sequences == 1,
          "--num-return-sequences > 1 needs --sample or --num-beams (greedy decoding gives one answer)");
}

// ---- HOI grammar ----------------------------------------------------------------------------

HoiGrammar::HoiGrammar(HoiVocab vocab, int64_t vocab_size, HoiMode mode, int max_new_tokens)
    : v_(vocab), mode_(mode), max_new_(max_new_tokens) {
  for (int64_t id :
       {v_.open, v_.close, v_.mask, v_.eos, v_.hand_first + v_.hand_count - 1, v_.object_first + v_.object_count - 1})
    check(id >= 0 && id < vocab_size, "HOI grammar: token id " + std::to_string(id) +
                                          " is outside the model's vocabulary of " + std::to_string(vocab_size) +
                                          "; resize the model after adding the HOI tokens");
  auto none = [&] { return torch::zeros({vocab_size}, torch::kBool); };
  auto hands = [&](torch::Tensor m) {
    m.narrow(0, v_.hand_first, v_.hand_count).fill_(true);
    return m;
  };
  auto objects = [&](torch::Tensor m) {
    m.narrow(0, v_.object_first, v_.object_count).fill_(true);
    return m;
  };
  auto with = [&](torch::Tensor m, int64_t id, bool on) {
    m[id] = on;
    return m;
  };
  masks_.resize(kStates);
  auto outside = torch::ones({vocab_size}, torch::kBool);
  outside.narrow(0, v_.hand_first, v_.hand_count).fill_(false);
  outside.narrow(0, v_.object_first, v_.object_count).fill_(false);
  outside[v_.close] = false;
  outside[v_.mask] = false;
  masks_[kOutside] = outside;
  masks_[kOpenOnly] = with(none(), v_.open, true);
  masks_[kHand] = hands(none());
  masks_[kObject] = objects(none());
  masks_[kHandOrClose] = with(hands(none()), v_.close, true);
  masks_[kCloseOnly] = with(none(), v_.close, true);
  masks_[kEosOnly] = with(none(), v_.eos, true);
}

HoiGrammar::State HoiGrammar::state(const std::vector<int64_t>& prefix) const {
  bool inside = false;
  int64_t pos = 0, streams = 0;
  for (int64_t id : prefix) {
    if (id == v_.open) {
      inside = true;
      pos = 0;
      ++streams;
    } else if (id == v_.close) {
      inside = false;
    } else if (inside) {
      ++pos;
    }
  }
  // Tokens that fit from here on; a stream is closed in time for </hoi> (and eos in kHoiOnly).
  const int64_t left = max_new_ > 0 ? max_new_ - static_cast<int64_t>(prefix.size()) : std::numeric_limits<int>::max();
  const int64_t tail = mode_ == HoiMode::kHoiOnly ? 1 : 0;
  if (inside) {
    if (pos % 3 == 2) return kObject;
    if (pos % 3 == 1 || pos == 0) return kHand;
    return left >= 3 + 1 + tail ? kHandOrClose : kCloseOnly;
  }
  if (mode_ == HoiMode::kHoiOnly) return streams == 0 ? kOpenOnly : kEosOnly;
  return kOutside;
}

torch::Tensor HoiGrammar::allowed(const std::vector<int64_t>& prefix) const {
  auto m = masks_[state(prefix)].clone();
  // Outside a stream <hoi> may open only when one whole window and </hoi> still fit.
  const int64_t left = max_new_ > 0 ? max_new_ - static_cast<int64_t>(prefix.size()) : std::numeric_limits<int>::max();
  if (state(prefix) == kOutside && left < 1 + 3 + 1) m[v_.open] = false;
  return m;
}

void HoiGrammar::apply(const std::vector<std::vector<int64_t>>& prefixes, torch::Tensor& scores) const {
  std::vector<torch::Tensor> rows;
  rows.reserve(prefixes.size());
  for (const auto& p : prefixes) rows.push_back(allowed(p));
  auto mask = torch::stack(rows).to(scores.device());
  scores.masked_fill_(mask.logical_not(), kNegInf);
}

NoRepeatNGram::NoRepeatNGram(int n) : n_(n) {
  check(n >= 1, "NoRepeatNGram: n must be at least 1, got " + std::to_string(n));
}

void NoRepeatNGram::apply(const std::vector<std::vector<int64_t>>& prefixes, torch::Tensor& scores) const {
  const auto k = static_cast<size_t>(n_ - 1);  // the n-gram's first n - 1 tokens end the prefix
  for (size_t r = 0; r < prefixes.size(); ++r) {
    const auto& p = prefixes[r];
    if (p.size() < k + 1 && n_ > 1) continue;  // no complete n-gram yet
    std::vector<int64_t> banned;
    for (size_t i = 0; i + k < p.size(); ++i)
      if (std::equal(p.begin() + static_cast<std::ptrdiff_t>(i), p.begin() + static_cast<std::ptrdiff_t>(i + k),
                     p.end() - static_cast<std::ptrdiff_t>(k)))
        banned.push_back(p[i + k]);
    if (banned.empty()) continue;
    auto row = scores.select(0, static_cast<int64_t>(r));
    row.index_fill_(0, torch::tensor(banned, torch::kLong).to(scores.device()), kNegInf);
  }
}

// ---- decoding -------------------------------------------------------------------------------

namespace {

struct Batch {
  torch::Tensor ids, mask;  // [B, Ts]
};

Batch pad_inputs(const std::vector<std::vector<int64_t>>& inputs, int64_t vocab, int64_t pad, torch::Device device) {
  check(!inputs.empty(), "generate: no inputs were given");
  size_t longest = 0;
  for (size_t i = 0; i < inputs.size(); ++i) {
    check(!inputs[i].empty(), "generate: input " + std::to_string(i) + " is empty; give a non-empty prompt");
    longest = std::max(longest, inputs[i].size());
  }
  auto ids = torch::full({static_cast<int64_t>(inputs.size()), static_cast<int64_t>(longest)}, pad, torch::kLong);
  auto mask = torch::zeros_like(ids);
  auto ia = ids.accessor<int64_t, 2>();
  auto ma = mask.accessor<int64_t, 2>();
  for (size_t i = 0; i < inputs.size(); ++i)
    for (size_t t = 0; t < inputs[i].size(); ++t) {
      const int64_t id = inputs[i][t];
      check(id >= 0 && id < vocab, "generate: input " + std::to_string(i) + " holds token id " + std::to_string(id) +
                                       ", outside the model's vocabulary of " + std::to_string(vocab));
      ia[i][t] = id;
      ma[i][t] = 1;
    }
  return {ids.to(device), mask.to(device)};
}

// min length, the caller's processors, and a guard that lets a row with no allowed token end.
void process(torch::Tensor& scores, const std::vector<std::vector<int64_t>>& prefixes, const GenerationOptions& o,
             int64_t eos, const std::vector<const LogitsProcessor*>& processors) {
  for (size_t r = 0; r < prefixes.size(); ++r)
    if (static_cast<int>(prefixes[r].size()) < o.min_new_tokens) scores[r][eos] = kNegInf;
  for (const auto* p : processors) p->apply(prefixes, scores);
  auto dead = std::get<0>(scores.max(-1)) == kNegInf;  // [R]
  if (dead.any().item<bool>()) {
    auto col = scores.select(1, eos);
    col.masked_fill_(dead, 0.0);
  }
}

// Temperature, top-k and top-p, then one draw per row (on the CPU, from a seeded engine).
std::vector<int64_t> sample(const torch::Tensor& scores, const GenerationOptions& o, std::mt19937_64& rng) {
  auto logits = scores.to(torch::kCPU, torch::kDouble) / o.temperature;  // [R, V]
  const int64_t V = logits.size(1);
  if (o.top_k > 0 && o.top_k < V) {
    auto kth = std::get<0>(logits.topk(o.top_k, -1)).select(1, o.top_k - 1).unsqueeze(1);
    logits = logits.masked_fill(logits < kth, kNegInf);
  }
  if (o.top_p < 1.0) {
    auto [sorted, order] = logits.sort(-1, /*descending=*/true);
    auto probs = torch::softmax(sorted, -1);
    auto before = probs.cumsum(-1) - probs;  // mass of the tokens ranked above
    auto drop_sorted = before >= o.top_p;    // keeps at least the top token
    auto drop = torch::zeros_like(drop_sorted).scatter(1, order, drop_sorted);
    logits = logits.masked_fill(drop, kNegInf);
  }
  auto probs = torch::softmax(logits, -1).contiguous();
  auto pa = probs.accessor<double, 2>();
  std::uniform_real_distribution<double> uni(0.0, 1.0);
  std::vector<int64_t> out(probs.size(0));
  for (int64_t r = 0; r < probs.size(0); ++r) {
    double u = uni(rng), acc = 0;
    int64_t pick = -1;
    for (int64_t t = 0; t < V; ++t) {
      if (pa[r][t] <= 0) continue;
      pick = t;  // the last token with mass absorbs rounding
      acc += pa[r][t];
      if (u < acc) break;
    }
    out[r] = pick;
  }
  return out;
}

// Runs the decoder on the newest tokens (cached) or the whole prefix (uncached); [R, V] logits.
struct Stepper {
  T5ModelImpl& model;
  const torch::Tensor& memory;
  const torch::Tensor& memory_mask;
  bool use_cache;
  DecoderCache cache;
  torch::Tensor seq;  // [R, t] start token + generated (uncached path)

  torch::Tensor logits(const torch::Tensor& last) {
    if (use_cache) return model.decode(last, memory, memory_mask, &cache).select(1, 0);
    seq = seq.defined() ? torch::cat({seq, last}, 1) : last;
    return model.decode(seq, memory, memory_mask).select(1, -1);
  }
  void keep_rows(const torch::Tensor& rows) {
    if (use_cache)
      cache.select_rows(rows);
    else
      seq = seq.index_select(0, rows.to(seq.device()));
  }
};

std::vector<std::vector<Generation>> search(T5ModelImpl& model, const torch::Tensor& memory, const torch::Tensor& mmask,
                                            int64_t B, const GenerationOptions& o,
                                            const std::vector<const LogitsProcessor*>& processors) {
  const auto& c = model.config();
  const int64_t nb = o.num_beams, V = c.vocab_size, R = B * nb;
  const auto device = memory.device();
  Stepper step{model, memory, mmask, o.use_cache, {}, {}};
  std::vector<std::vector<int64_t>> prefixes(R);
  std::vector<double> beam_scores(R, 0.0);
  for (int64_t r = 0; r < R; ++r)
    if (r % nb) beam_scores[r] = -1e9;  // the first step expands beam 0 only
  std::vector<std::vector<Generation>> hyps(B);
  std::vector<bool> done(B, false);
  auto add_hyp = [&](int64_t b, Generation g) {
    auto& h = hyps[b];
    h.push_back(std::move(g));
    std::sort(h.begin(), h.end(), [](const Generation& x, const Generation& y) { return x.score > y.score; });
    if (static_cast<int64_t>(h.size()) > nb) h.pop_back();
  };
  auto penalised = [&](double s, size_t len) {
    return s / std::pow(static_cast<double>(std::max<size_t>(len, 1)), o.length_penalty);
  };

  auto last = torch::full({R, 1}, c.decoder_start_token_id, torch::TensorOptions().dtype(torch::kLong).device(device));
  for (int t = 0; t < o.max_new_tokens; ++t) {
    auto scores = step.logits(last);
    process(scores, prefixes, o, c.eos_token_id, processors);
    auto logp = torch::log_softmax(scores, -1).to(torch::kCPU, torch::kDouble);
    logp = logp + torch::tensor(beam_scores, torch::kDouble).unsqueeze(1);
    auto [vals, idx] = logp.view({B, nb * V}).topk(std::min<int64_t>(2 * nb, nb * V), -1);
    auto va = vals.accessor<double, 2>();
    auto ia = idx.accessor<int64_t, 2>();
    std::vector<int64_t> rows, tokens;
    std::vector<double> scores_next;
    std::vector<std::vector<int64_t>> next_prefixes;
    for (int64_t b = 0; b < B; ++b) {
      int64_t filled = 0;
      if (!done[b]) {
        for (int64_t rank = 0; rank < vals.size(1) && filled < nb; ++rank) {
          const double s = va[b][rank];
          if (!std::isfinite(s)) break;
          const int64_t row = b * nb + ia[b][rank] / V, tok = ia[b][rank] % V;
          if (tok == c.eos_token_id) {
            if (rank < nb) add_hyp(b, {prefixes[row], true, penalised(s, prefixes[row].size() + 1)});
            continue;
          }
          rows.push_back(row);
          tokens.push_back(tok);
          scores_next.push_back(s);
          next_prefixes.push_back(prefixes[row]);
          next_prefixes.back().push_back(tok);
          ++filled;
        }
        if (static_cast<int64_t>(hyps[b].size()) == nb &&
            (filled == 0 || hyps[b].back().score >= penalised(scores_next[rows.size() - filled], t + 1)))
          done[b] = true;
      }
      for (; filled < nb; ++filled) {  // finished inputs (or no live candidate) keep placeholder rows
        rows.push_back(b * nb);
        tokens.push_back(c.pad_token_id);
        scores_next.push_back(-1e9);
        next_prefixes.push_back(prefixes[b * nb]);
      }
      if (done[b]) {  // placeholders only
        for (int64_t j = 0; j < nb; ++j) {
          const size_t k = rows.size() - nb + j;
          tokens[k] = c.pad_token_id;
          scores_next[k] = -1e9;
        }
      }
    }
    if (std::all_of(done.begin(), done.end(), [](bool d) { return d; })) break;
    auto row_t = torch::tensor(rows, torch::kLong);
    step.keep_rows(row_t);
    prefixes = std::move(next_prefixes);
    beam_scores = scores_next;
    last = torch::tensor(tokens, torch::kLong).unsqueeze(1).to(device);
  }
  for (int64_t b = 0; b < B; ++b) {
    if (done[b]) continue;
    for (int64_t j = 0; j < nb; ++j) {
      const int64_t r = b * nb + j;
      if (beam_scores[r] > -1e8) add_hyp(b, {prefixes[r], false, penalised(beam_scores[r], prefixes[r].size())});
    }
  }
  for (auto& h : hyps) h.resize(std::min<size_t>(h.size(), static_cast<size_t>(o.num_return_sequences)));
  return hyps;
}

}  // namespace

namespace {

// Encoder pass shared by both entry points; restores the model's training flag on exit.
struct Prepared {
  torch::Tensor memory, mask;
  int64_t batch;
};

Prepared prepare(T5ModelImpl& model, const std::vector<std::vector<int64_t>>& inputs) {
  const auto& c = model.config();
  auto batch = pad_inputs(inputs, c.vocab_size, c.pad_token_id, model.shared->weight.device());
  return {model.encode(batch.ids, batch.mask), batch.mask, batch.ids.size(0)};
}

struct EvalMode {
  T5ModelImpl& model;
  bool was_training;
  explicit EvalMode(T5ModelImpl& m) : model(m), was_training(m.is_training()) { m.eval(); }
  ~EvalMode() {
    if (was_training) model.train();
  }
};

}  // namespace

std::vector<std::vector<Generation>> beam_search(T5ModelImpl& model, const std::vector<std::vector<int64_t>>& inputs,
                                                 const GenerationOptions& options,
                                                 const std::vector<const LogitsProcessor*>& processors) {
  options.validate();
  check(!options.do_sample, "beam search does not sample; drop --sample");
  torch::NoGradGuard no_grad;
  EvalMode eval(model);
  auto p = prepare(model, inputs);
  const int64_t nb = options.num_beams;
  return search(model, p.memory.repeat_interleave(nb, 0), p.mask.repeat_interleave(nb, 0), p.batch, options,
                processors);
}

std::vector<std::vector<Generation>> generate(T5ModelImpl& model, const std::vector<std::vector<int64_t>>& inputs,
                                              const GenerationOptions& options,
                                              const std::vector<const LogitsProcessor*>& processors) {
  if (options.num_beams > 1) return beam_search(model, inputs, options, processors);
  options.validate();
  const auto& c = model.config();
  const auto device = model.shared->weight.device();
  torch::NoGradGuard no_grad;
  EvalMode eval(model);
  // With guidance the unconditional prompt rides along as one more input; its R decoder rows
  // follow the R conditioned ones in every step's batch.
  const bool guided = options.guidance != 1.0;
  std::vector<std::vector<int64_t>> with_unconditional;
  if (guided) {
    with_unconditional = inputs;
    with_unconditional.push_back(options.unconditional);
  }
  auto p = prepare(model, guided ? with_unconditional : inputs);
  const int64_t B = static_cast<int64_t>(inputs.size());
  const int64_t per = options.num_return_sequences, R = B * per;
  auto mem = p.memory.narrow(0, 0, B).repeat_interleave(per, 0);
  auto mm = p.mask.narrow(0, 0, B).repeat_interleave(per, 0);
  if (guided) {
    mem = torch::cat({mem, p.memory.narrow(0, B, 1).expand({R, -1, -1})}, 0);
    mm = torch::cat({mm, p.mask.narrow(0, B, 1).expand({R, -1})}, 0);
  }
  Stepper step{model, mem, mm, options.use_cache, {}, {}};
  std::vector<std::vector<int64_t>> prefixes(R);
  std::vector<Generation> gens(R);
  std::mt19937_64 rng(options.seed);
  auto last = torch::full({R, 1}, c.decoder_start_token_id, torch::TensorOptions().dtype(torch::kLong).device(device));
  for (int t = 0; t < options.max_new_tokens; ++t) {
    auto scores = step.logits(guided ? torch::cat({last, last}, 0) : last);
    if (guided) {
      auto cond = torch::log_softmax(scores.narrow(0, 0, R), -1);
      auto uncond = torch::log_softmax(scores.narrow(0, R, R), -1);
      scores = uncond + options.guidance * (cond - uncond);
    }
    process(scores, prefixes, options, c.eos_token_id, processors);
    std::vector<int64_t> pick;
    if (options.do_sample) {
      pick = sample(scores, options, rng);
    } else {
      auto am = scores.argmax(-1).to(torch::kCPU);
      pick.assign(am.data_ptr<int64_t>(), am.data_ptr<int64_t>() + R);
    }
    auto logp = torch::log_softmax(scores, -1).to(torch::kCPU, torch::kDouble);
    auto la = logp.accessor<double, 2>();
    bool all_done = true;
    for (int64_t r = 0; r < R; ++r) {
      if (gens[r].finished) {
        pick[r] = c.pad_token_id;
        continue;
      }
      gens[r].score += la[r][pick[r]];
      if (pick[r] == c.eos_token_id) {
        gens[r].finished = true;
      } else {
        prefixes[r].push_back(pick[r]);
        all_done = false;
      }
    }
    if (all_done) break;
    last = torch::tensor(pick, torch::kLong).unsqueeze(1).to(device);
  }
  std::vector<std::vector<Generation>> out(B);
  for (int64_t r = 0; r < R; ++r) {
    gens[r].ids = prefixes[r];
    out[r / per].push_back(gens[r]);
  }
  return out;
}

}  // namespace hoi::lm

#include "hoi/eval/caption_metrics.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdlib>
#include <map>
#include <set>

#include "hoi/core/error.h"
#include "hoi/eval/evaluator.h"

namespace hoi::eval {
namespace {

using NGram = std::vector<std::string>;
using Counts = std::map<NGram, int>;

// n-gram counts of every order 1..max_n.
Counts ngram_counts(const Words& w, int max_n) {
  Counts c;
  for (int n = 1; n <= max_n; ++n)
    for (size_t i = 0; i + static_cast<size_t>(n) <= w.size(); ++i)
      ++c[NGram(w.begin() + static_cast<std::ptrdiff_t>(i), w.begin() + static_cast<std::ptrdiff_t>(i) + n)];
  return c;
}

void check_pairs(size_t candidates, const std::vector<std::vector<Words>>& references) {
  check(candidates > 0, "caption scores: no candidate captions were given");
  check(candidates == references.size(), "caption scores: " + std::to_string(candidates) + " candidates but " +
                                             std::to_string(references.size()) + " reference sets");
  for (size_t i = 0; i < references.size(); ++i)
    check(!references[i].empty(), "caption scores: candidate " + std::to_string(i) + " has no reference caption");
}

size_t lcs_length(const Words& a, const Words& b) {
  std::vector<size_t> prev(b.size() + 1, 0), cur(b.size() + 1, 0);
  for (size_t i = 1; i <= a.size(); ++i) {
    for (size_t j = 1; j <= b.size(); ++j)
      cur[j] = a[i - 1] == b[j - 1] ? prev[j - 1] + 1 : std::max(prev[j], cur[j - 1]);
    std::swap(prev, cur);
  }
  return prev[b.size()];
}

// CIDEr's tf-idf vector of one sentence, per order, with its norms and length.
struct TfIdf {
  std::vector<std::map<NGram, double>> vec;
  std::vector<double> norm;
  double length = 0;
};

TfIdf tf_idf(const Words& w, const std::map<NGram, int>& df, double log_docs, int max_n) {
  TfIdf t;
  t.vec.resize(static_cast<size_t>(max_n));
  t.norm.assign(static_cast<size_t>(max_n), 0.0);
  for (const auto& [g, tf] : ngram_counts(w, max_n)) {
    auto it = df.find(g);
    const double idf = log_docs - std::log(std::max(1.0, it == df.end() ? 0.0 : static_cast<double>(it->second)));
    const double v = tf * idf;
    t.vec[g.size() - 1][g] = v;
    t.norm[g.size() - 1] += v * v;
  }
  for (auto& n : t.norm) n = std::sqrt(n);
  t.length = static_cast<double>(w.size());
  return t;
}

}  // namespace

std::vector<std::string> metric_words(const std::string& caption) {
  std::vector<std::string> out;
  for (auto& w : caption_words(caption))
    if (std::isalnum(static_cast<unsigned char>(w[0])) || static_cast<unsigned char>(w[0]) >= 0x80)
      out.push_back(std::move(w));
  return out;
}

double corpus_bleu(const std::vector<Words>& candidates, const std::vector<std::vector<Words>>& references, int n) {
  check_pairs(candidates.size(), references);
  check(n >= 1, "BLEU: the order must be at least 1, got " + std::to_string(n));
  std::vector<double> matched(static_cast<size_t>(n), 0), total(static_cast<size_t>(n), 0);
  double cand_len = 0, ref_len = 0;
  for (size_t i = 0; i < candidates.size(); ++i) {
    const auto& c = candidates[i];
    const auto counts = ngram_counts(c, n);
    std::map<NGram, int> max_ref;
    size_t closest = references[i].front().size();
    for (const auto& r : references[i]) {
      for (const auto& [g, k] : ngram_counts(r, n)) max_ref[g] = std::max(max_ref[g], k);
      const auto d = [&](size_t l) { return std::llabs(static_cast<long long>(l) - static_cast<long long>(c.size())); };
      if (d(r.size()) < d(closest) || (d(r.size()) == d(closest) && r.size() < closest)) closest = r.size();
    }
    for (const auto& [g, k] : counts) {
      auto it = max_ref.find(g);
      matched[g.size() - 1] += std::min(k, it == max_ref.end() ? 0 : it->second);
    }
    for (int k = 1; k <= n; ++k) total[static_cast<size_t>(k - 1)] += std::max(0, static_cast<int>(c.size()) - k + 1);
    cand_len += static_cast<double>(c.size());
    ref_len += static_cast<double>(closest);
  }
  double log_sum = 0;
  for (int k = 0; k < n; ++k) {
    if (matched[static_cast<size_t>(k)] == 0) return 0.0;  // no match of this order: BLEU is 0
    log_sum += std::log(matched[static_cast<size_t>(k)] / total[static_cast<size_t>(k)]);
  }
  const double brevity = cand_len < ref_len ? std::exp(1.0 - ref_len / cand_len) : 1.0;
  return brevity * std::exp(log_sum / n);
}

double rouge_l(const Words& candidate, const std::vector<Words>& references, double beta) {
  check(!references.empty(), "ROUGE-L: the candidate has no reference caption");
  if (candidate.empty()) return 0.0;
  double best_p = 0, best_r = 0;
  for (const auto& r : references) {
    if (r.empty()) continue;
    const double l = static_cast<double>(lcs_length(candidate, r));
    best_p = std::max(best_p, l / static_cast<double>(candidate.size()));
    best_r = std::max(best_r, l / static_cast<double>(r.size()));
  }
  if (best_p == 0 || best_r == 0) return 0.0;
  return (1 + beta * beta) * best_p * best_r / (best_r + beta * beta * best_p);
}

double cider_d(const std::vector<Words>& candidates, const std::vector<std::vector<Words>>& references, double sigma) {
  check_pairs(candidates.size(), references);
  constexpr int kMaxN = 4;
  std::map<NGram, int> df;  // candidates whose reference set holds the n-gram
  for (const auto& refs : references) {
    std::set<NGram> in_set;
    for (const auto& r : refs)
      for (const auto& [g, k] : ngram_counts(r, kMaxN)) in_set.insert(g);
    for (const auto& g : in_set) ++df[g];
  }
  const double log_docs = std::log(static_cast<double>(references.size()));
  double sum = 0;
  for (size_t i = 0; i < candidates.size(); ++i) {
    const TfIdf c = tf_idf(candidates[i], df, log_docs, kMaxN);
    double score = 0;
    for (const auto& ref : references[i]) {
      const TfIdf r = tf_idf(ref, df, log_docs, kMaxN);
      const double delta = c.length - r.length;
      for (int n = 0; n < kMaxN; ++n) {
        double v = 0;
        for (const auto& [g, w] : c.vec[static_cast<size_t>(n)]) {
          auto it = r.vec[static_cast<size_t>(n)].find(g);
          if (it != r.vec[static_cast<size_t>(n)].end()) v += std::min(w, it->second) * it->second;
        }
        if (c.norm[static_cast<size_t>(n)] != 0 && r.norm[static_cast<size_t>(n)] != 0)
          v /= c.norm[static_cast<size_t>(n)] * r.norm[static_cast<size_t>(n)];
        score += v * std::exp(-delta * delta / (2 * sigma * sigma));
      }
    }
    sum += score / kMaxN / static_cast<double>(references[i].size()) * 10.0;
  }
  return sum / static_cast<double>(candidates.size());
}

CaptionScores caption_scores(const std::vector<std::string>& candidates,
                             const std::vector<std::vector<std::string>>& references) {
  check(candidates.size() == references.size(), "caption scores: " + std::to_string(candidates.size()) +
                                                    " candidates but " + std::to_string(references.size()) +
                                                    " reference sets");
  std::vector<Words> c;
  std::vector<std::vector<Words>> r;
  for (const auto& s : candidates) c.push_back(metric_words(s));
  for (const auto& refs : references) {
    r.emplace_back();
    for (const auto& s : refs) r.back().push_back(metric_words(s));
  }
  check_pairs(c.size(), r);
  CaptionScores out;
  out.bleu1 = corpus_bleu(c, r, 1);
  out.bleu4 = corpus_bleu(c, r, 4);
  double rl = 0;
  for (size_t i = 0; i < c.size(); ++i) rl += rouge_l(c[i], r[i]);
  out.rouge_l = rl / static_cast<double>(c.size());
  out.cider = cider_d(c, r);
  return out;
}

}  // namespace hoi::eval

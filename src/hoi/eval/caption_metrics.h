// Caption overlap scores against reference captions, computed the way COCO's caption evaluation
// (pycocoevalcap) does, so numbers compare with MotionGPT's and TM2T's text tables:
//  - BLEU-n: corpus level; clipped n-gram matches and candidate n-gram counts summed over all
//    candidates, geometric mean of the 1..n precisions, brevity penalty exp(1 - r/c) when the
//    candidates' total length c is below r, the sum of each candidate's closest reference length
//    (the shorter one on a tie);
//  - ROUGE-L: per candidate the longest common subsequence with each reference, the best
//    precision and the best recall over the references, F-measure with beta 1.2; mean over
//    candidates;
//  - CIDEr-D: per candidate, for n = 1..4 the cosine of tf-idf n-gram vectors against each
//    reference (document frequency = the candidates' reference sets containing the n-gram, idf
//    log(#candidates / df)), the candidate's weights clipped by the reference's, times the length
//    penalty exp(-(l_c - l_r)^2 / (2 * 6^2)); averaged over n and references, times 10; mean over
//    candidates.
// Words are caption_words() without punctuation tokens (COCO's tokenizer drops punctuation).
#pragma once
#include <string>
#include <vector>

namespace hoi::eval {

// Lower-cased words of a caption without punctuation: "The hand, then it." -> {the, hand, then, it}.
std::vector<std::string> metric_words(const std::string& caption);

struct CaptionScores {
  double bleu1 = 0, bleu4 = 0;  // corpus BLEU-1 and BLEU-4, in [0, 1]
  double rouge_l = 0;           // in [0, 1]
  double cider = 0;             // CIDEr-D (x10: 10 for a candidate equal to its only reference of unique words)
};

// candidates[i] is scored against references[i] (at least one each). Throws hoi::Error when the
// sizes differ, nothing is given, or a candidate has no reference.
CaptionScores caption_scores(const std::vector<std::string>& candidates,
                             const std::vector<std::vector<std::string>>& references);

// The parts, on word lists (for tests and other tokenisations).
using Words = std::vector<std::string>;
double corpus_bleu(const std::vector<Words>& candidates, const std::vector<std::vector<Words>>& references, int n);
double rouge_l(const Words& candidate, const std::vector<Words>& references, double beta = 1.2);
double cider_d(const std::vector<Words>& candidates, const std::vector<std::vector<Words>>& references,
               double sigma = 6.0);

}  // namespace hoi::eval

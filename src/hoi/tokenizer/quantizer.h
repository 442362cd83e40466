// Vector quantiser with an EMA codebook and dead-code reset (as in T2M-GPT's QuantizeEMAReset):
// nearest code by squared distance, straight-through gradients, commitment loss ||z - sg[q]||^2.
// The codebook, its EMA sums and counts are buffers, so they are saved with the model.
#pragma once
#include <torch/nn/module.h>
#include <torch/types.h>

#include <memory>

#include "hoi/dist/communicator.h"

namespace hoi::tokenizer {

struct QuantizerOutput {
  torch::Tensor quantized;   // [N, D] straight-through: z + sg[q - z]
  torch::Tensor codes;       // [N] int64
  torch::Tensor commit;      // scalar mean ||z - sg[q]||^2
  torch::Tensor perplexity;  // scalar exp(entropy) of the batch's code histogram
};

class EmaQuantizerImpl : public torch::nn::Module {
 public:
  // A code is dead, and reset, when its EMA count falls below dead_ratio * N / codes for a batch
  // of N latents: a share of what a code would get if all were used equally. (T2M-GPT resets
  // below a count of 1, which with small batches re-initialises codes every step.)
  EmaQuantizerImpl(int64_t codes, int64_t dim, double decay = 0.99, double dead_ratio = 0.1);

  // z [N, D]. In training mode the codebook is updated from z (first call: initialised from z);
  // dead codes are reset to random rows of z. z may stack `streams` equal blocks (both hands);
  // on several ranks each block is gathered over the ranks on its own, so the rows line up as
  // one process with the whole batch would stack them.
  QuantizerOutput forward(const torch::Tensor& z, int64_t streams = 1);
  // Nearest code per row of z [N, D] -> [N] (no update).
  torch::Tensor nearest(const torch::Tensor& z) const;
  // Code vectors for ids [...] -> [..., D]; throws hoi::Error for ids out of range.
  torch::Tensor lookup(const torch::Tensor& ids) const;

  int64_t num_codes() const { return codes_; }
  int64_t dim() const { return dim_; }
  const torch::Tensor& codebook() const { return codebook_; }
  const torch::Tensor& code_count() const { return code_count_; }
  bool initialised() const { return initialised_.item<bool>(); }

  // The EMA update and reset on its own (forward calls it in training mode); exposed for tests.
  void update(const torch::Tensor& z, const torch::Tensor& codes, int64_t streams = 1);

  // Training on several ranks: the EMA sums and counts are summed over the ranks, and the
  // initialisation and dead-code resets draw from every rank's latents on rank 0 and are
  // broadcast, so the codebook stays the same everywhere (and equals one process's with the
  // whole batch). Null: this process alone.
  void set_communicator(std::shared_ptr<dist::Communicator> comm) { comm_ = std::move(comm); }

 private:
  int64_t codes_, dim_;
  double decay_, dead_ratio_;
  torch::Tensor codebook_, code_sum_, code_count_, initialised_;
  std::shared_ptr<dist::Communicator> comm_;
  bool distributed() const { return comm_ && comm_->world_size() > 1; }
  // Every rank's rows of z, block by block in rank order (z itself for one process).
  torch::Tensor all_rows(const torch::Tensor& z, int64_t streams) const;
};
TORCH_MODULE(EmaQuantizer);

}  // namespace hoi::tokenizer

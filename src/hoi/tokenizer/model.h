// The HOI tokenizer (paper §3.3-3.4, DESIGN §6): a VQ-VAE over 208-float HOI frames, in three
// variants. `decomposed` (ours): PointNet shape feature c_o conditions a hand encoder shared by
// both hands (with a learned handedness embedding) and an object encoder; hand and object
// codebooks; the object decoder D_o(ẑ_o + c_o) runs first and the hand decoder reads
// handedness-specific projections of ẑ_l, ẑ_r, ẑ_o plus c_o, conditioned on the decoded object
// motion (eq. 2). `joint`: one encoder / codebook / decoder over all 208 features. `separate`:
// independent VQ-VAEs for a hand and for the object. Features are normalised with per-feature
// mean/std stored in the model's buffers.
#pragma once
#include <torch/nn/module.h>
#include <torch/nn/modules/embedding.h>
#include <torch/types.h>

#include "hoi/tokenizer/config.h"
#include "hoi/tokenizer/networks.h"
#include "hoi/tokenizer/quantizer.h"

namespace hoi::tokenizer {

struct VqOutput {
  torch::Tensor recon;          // [B, T, 208] normalised features
  torch::Tensor codes;          // [B, T / frames_per_code, S] int64, S = num_streams()
  torch::Tensor commit;         // scalar, summed over the quantised latents
  torch::Tensor perplexity[2];  // hand (or joint) codebook, object codebook (undefined for joint)
};

class HoiVqVaeImpl : public torch::nn::Module {
 public:
  explicit HoiVqVaeImpl(const ModelConfig& config);

  const ModelConfig& config() const { return config_; }
  // Keeps a part fixed in training (TrainConfig::freeze: "none", "hands", "encoders"; decomposed
  // only): its parameters stop requiring gradients and its codebooks stop their EMA updates and
  // dead-code resets, in training mode as well.
  void freeze(const std::string& part);
  void train(bool on = true) override;
  // Token streams per window: 3 (left hand, right hand, object) or 1 (joint).
  int num_streams() const { return config_.variant == Variant::joint ? 1 : 3; }
  // Codebooks: [0] hand (joint: the one codebook), [1] object (not for joint).
  int num_codebooks() const { return config_.variant == Variant::joint ? 1 : 2; }
  EmaQuantizer& codebook(int i);
  // How far a token's effect on the decode reaches: frames either side of the token's own
  // frames outside which changing token stream s leaves every decoded frame as it was, or -1
  // where it can move any frame (the decomposed object stream, read by the hand decoder through
  // the object motion encoder as well). From the decoder's layers (MotionDecoder::reach_frames).
  int64_t token_reach_frames(int s) const;
  // Codebook of token stream s.
  int stream_codebook(int s) const { return config_.variant == Variant::joint ? 0 : (s == 2 ? 1 : 0); }

  // The model's feature space: frames as they are, or with relative_hands the hands'
  // translations minus the object's. [..., 208] both ways (exact inverses).
  torch::Tensor to_feature_space(const torch::Tensor& frames) const;
  torch::Tensor from_feature_space(const torch::Tensor& features) const;
  // Normalisation statistics (per-feature mean and std of the training frames in feature space).
  void set_normalization(const torch::Tensor& mean, const torch::Tensor& std);
  // frames -> normalised features, and back to frames.
  torch::Tensor normalize(const torch::Tensor& frames) const;  // [..., 208]
  torch::Tensor denormalize(const torch::Tensor& features) const;

  // x [B, T, 208] normalised, T a multiple of frames_per_code; points [B, P, 3] canonical object
  // points (metres). Training mode updates the codebooks and applies MAE-style latent masking
  // with probability mask_prob per window and entity.
  // With code_phases, `phase` [B] (int64) is the phase of each row's first window; undefined
  // means 0, except in training mode, where each row draws one at random (a training window is
  // cut anywhere in a sequence, and the model must work from every phase).
  VqOutput forward(const torch::Tensor& x, const torch::Tensor& points, double mask_prob = 0.0,
                   const torch::Tensor& phase = {});
  // Token ids [B, T', S] of normalised features (no codebook update); the first window has
  // phase `phase` (undefined: 0, as for a whole sequence).
  torch::Tensor encode(const torch::Tensor& x, const torch::Tensor& points, const torch::Tensor& phase = {});
  // The encoder's latents [B, D, T'] per stream before quantisation (no gradient); `phase` as in
  // encode.
  std::vector<torch::Tensor> encoder_latents(const torch::Tensor& x, const torch::Tensor& points,
                                             const torch::Tensor& phase = {});
  // Normalised features [B, T' * frames_per_code, 208] from token ids [B, T', S]. With
  // `object_motion` (decomposed only: [B, T, 10], the object block of an earlier decode of the
  // same object codes) the object decoder is skipped and that motion used; one motion [1, T, 10]
  // serves every row, and its encoding by the hand decoder's motion encoder runs once. Points
  // [1, P, 3] likewise serve every row, with one PointNet pass.
  torch::Tensor decode(const torch::Tensor& codes, const torch::Tensor& points, const torch::Tensor& phase = {},
                       const torch::Tensor& object_motion = {});
  // The code search's decodes of one hand token's candidates (decomposed only). hand_trace keeps
  // the hand decoder's pass over token ids `codes` [1, T', 3] with the object motion
  // `object_motion` [1, T, 10] (as decode takes it); decode_hand_candidates then gives, for rows
  // equal to those codes except hand stream s (0 or 1) of window t, which takes each of
  // `candidates` [K], the normalised features [K, *f1 - *f0, 208] of the frames [*f0, *f1) the
  // token reaches: decode()'s numbers there, computed on that cone alone.
  struct HandTrace {
    MotionDecoderImpl::Trace decoder;
    std::vector<torch::Tensor> z;  // the codes' latents per stream [1, D, T']
    torch::Tensor object;          // the object motion [1, 10, T]
  };
  HandTrace hand_trace(const torch::Tensor& codes, const torch::Tensor& points, const torch::Tensor& object_motion,
                       const torch::Tensor& phase = {});
  torch::Tensor decode_hand_candidates(const HandTrace& trace, int s, int64_t t, const torch::Tensor& candidates,
                                       int64_t* f0, int64_t* f1);
  // object_frame_hands: the hand decoder's [B, 218, T] output and the decoded object motion
  // [B, 10, T] (normalised) -> the 198 normalised hand features, each wrist gated between its
  // world prediction and its object-frame prediction carried by the decoded object pose.
  torch::Tensor compose_hands(const torch::Tensor& hands, const torch::Tensor& obj) const;

 private:
  torch::Tensor shape_feature(const torch::Tensor& points);  // [B, code_dim] or undefined
  // Latents [B, D, T'] per stream; `phase` as in forward (defined when code_phases > 0).
  std::vector<torch::Tensor> latents(const torch::Tensor& x, const torch::Tensor& c, const torch::Tensor& phase);
  torch::Tensor decode_latents(std::vector<torch::Tensor> z, const torch::Tensor& c, const torch::Tensor& phase,
                               const torch::Tensor& object_motion = {});
  // code_phases: the rows' first-window phases [B] (zeros when undefined), checked.
  torch::Tensor first_phase(const torch::Tensor& phase, int64_t B, const torch::Device& device) const;
  // The embedding `table` of each code position's phase, [B, W, windows * repeat]: every
  // window's phase repeated `repeat` times (frames_per_code for the encoders, 1 for the decoders).
  torch::Tensor phase_condition(torch::nn::Embedding table, const torch::Tensor& phase, int64_t windows,
                                int64_t repeat) const;
  void check_input(const torch::Tensor& x, const torch::Tensor& points, const char* what) const;

  ModelConfig config_;
  PointNet pointnet_{nullptr};
  torch::nn::Linear cond_hand_{nullptr}, cond_object_{nullptr};
  torch::nn::Embedding handedness_{nullptr};
  // code_phases: phase embeddings of the hand and object encoders and decoders.
  torch::nn::Embedding phase_hand_enc_{nullptr}, phase_object_enc_{nullptr}, phase_hand_dec_{nullptr},
      phase_object_dec_{nullptr};
  MotionEncoder hand_enc_{nullptr}, object_enc_{nullptr}, motion_enc_{nullptr};
  MotionDecoder hand_dec_{nullptr}, object_dec_{nullptr};
  torch::nn::Conv1d proj_left_{nullptr}, proj_right_{nullptr}, proj_object_{nullptr};
  EmaQuantizer hand_q_{nullptr}, object_q_{nullptr};
  torch::Tensor mean_, std_;
  bool frozen_codebook_[2] = {false, false};
};
TORCH_MODULE(HoiVqVae);

// Canonical object points for PointNet: `n` of the object's 1024 surface samples, evenly strided.
torch::Tensor subsample_points(const torch::Tensor& points, int n);

}  // namespace hoi::tokenizer

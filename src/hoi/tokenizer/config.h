// What defines a tokenizer: the variant (decomposed / joint / separate, paper Table 3), network
// sizes, codebooks, loss weights and training schedule. Presets tiny / small / paper; stored as
// JSON next to every checkpoint so a model folder is self-describing.
#pragma once
#include <nlohmann/json.hpp>

#include <string>

namespace hoi::tokenizer {

enum class Variant {
  decomposed,  // ours: hand + object codebooks, PointNet conditioning, object-conditioned hand decoder
  joint,       // one encoder and one codebook over all 208 features
  separate,    // two independent VQ-VAEs (hands, object), no cross conditioning
};
const char* to_string(Variant v);
Variant variant_from_string(const std::string& s);  // throws hoi::Error listing the choices

struct ModelConfig {
  Variant variant = Variant::decomposed;
  int width = 128;           // channels of the conv stacks
  int depth = 2;             // dilated residual blocks per resolution
  int dilation_growth = 3;   // dilation of block i is growth^(depth-1-i)
  int down_t = 2;            // stride-2 stages: frames per code = 2^down_t (4)
  int code_dim = 128;        // latent and code width
  int hand_codes = 512;      // hand codebook size (shared by both hands)
  int object_codes = 512;    // object codebook size (joint: the one codebook)
  int pointnet_width = 128;  // hidden width of the PointNet shape encoder
  int points = 256;          // canonical object points fed to PointNet
  double ema_decay = 0.99;   // codebook EMA
  // Hands' translations relative to the object's current position (world axes) in the model's
  // feature space; decoding adds the decoded object translation back (see docs/tokenizer.md).
  bool relative_hands = false;
  // Decomposed only: the hand encoder also reads each wrist's pose in the object's frame, and the
  // hand decoder predicts the wrist both in the world and in the decoded object's frame with a
  // per-frame gate between them, so a hand that holds the object follows it (docs/tokenizer.md).
  bool object_frame_hands = false;
  // Decomposed only; 0 = off. Each code position carries a phase, its window index modulo
  // code_phases (counted from the sequence's first window), and both encoders and decoders add a
  // learned embedding of it: a hand that stays still over several windows then gets differently
  // quantised codes whose errors the decoder can average out (docs/tokenizer.md).
  int code_phases = 0;
  bool quantize = true;     // false: a plain autoencoder (a diagnostic upper bound, no tokens)
  double dead_ratio = 0.1;  // dead-code threshold, as a share of the mean count per code (quantizer.h)
  int frames_per_code() const { return 1 << down_t; }
};

struct LossConfig {
  double translation_weight = 10;  // reconstruction weight of the hand and object translation features
  double root_weight = 3;          // ... of the wrist and object rotations and the articulation
  // ... of the wrist rotations alone when positive (0: root_weight's): the wrist's rotation moves
  // the keypoints through the hand's lever, the object's does not move them at all.
  double wrist_weight = 0;
  // ... of the object's articulation angle alone when positive (0: root_weight's). Opening a lid
  // is a few percent of the training frames; at root_weight an L1 decoder keeps it closed.
  double articulation_weight = 0;
  double recon_velocity = 0.5;  // weight of the velocity (frame-difference) reconstruction term
  double commit = 0.02;         // alpha, eq. 3
  double penetration = 0.1;     // lambda, eq. 4 (on squared depth in cm^2)
  double contact = 0.02;        // beta, eq. 5 (Huber of the distance error, cm, of keypoints within phi)
  double region = 0.02;         // gamma, eq. 6 (cm)
  // Weight of the hand keypoint error (mean distance in cm of both hands' 21 keypoints, world
  // frame, on the geometric frames; geometry_loss.h keypoint_error_cm). It weighs each hand
  // feature by what it moves the keypoints, as MPJPE does; 0 = off. Not scaled by geo_start/ramp.
  double keypoint = 0;
  double phi_m = 0.02;       // contact-approach threshold
  double tau_m = 0.005;      // contact-region threshold
  int geo_vertices = 192;    // hand vertices (evenly strided) used by the geometric losses
  int geo_frame_stride = 4;  // every n-th frame of a window enters the geometric losses
  double mask_prob = 0.1;    // MAE-style zeroing of each latent (per window and entity)
  double geo_start = 0.3;    // share of the steps before the geometric losses start ...
  double geo_ramp = 0.2;     // ... and over which their weights ramp up to full
  std::string recon = "l1";  // reconstruction loss: "l1" (eq. 3) or "smooth_l1"
  // The articulation angle's own reconstruction error: "" (recon's), "l1", "smooth_l1" or "l2". Under
  // L1 a decoder whose latents say little about a lid keeps it at the median, closed, and the
  // gradient gives it no reason to learn more; a squared error grows with the miss.
  std::string articulation_recon;
};

struct TrainConfig {
  int steps = 8000;
  int batch = 32;
  int window = 64;            // frames per training window
  int objects_per_batch = 4;  // windows come in this many same-object blocks (0 = independent)
  // Which sequence a training window comes from: "sequence" (each sequence equally likely) or
  // "frame" (each sequence with probability proportional to its length, so every frame is about
  // equally likely to be trained on, as the evaluation weighs frames). Validation windows always
  // use "sequence", so validation numbers stay comparable across runs.
  std::string sampling = "sequence";
  double lr = 1e-3;
  double weight_decay = 0.0;
  int warmup = 300;
  double min_lr_ratio = 0.1;  // cosine decay to lr * min_lr_ratio
  double clip = 1.0;          // gradient-norm clip (0 = off)
  int val_every = 500;
  int save_every = 500;
  int log_every = 50;
  int val_windows = 256;
  uint64_t seed = 0;
  // What a fine-tune keeps fixed (decomposed only; needs --init or --resume): "none"; "hands"
  // (PointNet, the hand encoder and the hand codebook: every hand token keeps its meaning);
  // "encoders" (every encoder and both codebooks: every sequence keeps its token ids, so a
  // language model trained on them stays valid, and only the decoders learn).
  std::string freeze = "none";
};

// How the model folder decodes; training ignores it.
struct DecodeConfig {
  // Steps of decode-time penetration refinement (refine.h) that every decode of this model runs;
  // 0 = off. The CLI's --refine overrides it.
  int refine_steps = 0;
};

// How the model folder encodes; training ignores it.
struct EncodeConfig {
  // Sweeps of analysis-by-synthesis code search (search.h) that every encode of this model runs;
  // 0 = the nearest codes. The CLI's --search overrides it.
  int search_sweeps = 0;
  int search_candidates = 16;  // codes considered per token
  // Weight (mm per cm³) of the decoded hands' interpenetration volume estimate in the search's
  // objective (SearchOptions::penetration_weight); 0 = keypoints and object points only.
  double search_penetration = 0.0;
};

struct TokenizerConfig {
  std::string preset = "small";
  ModelConfig model;
  LossConfig loss;
  TrainConfig train;
  EncodeConfig encode;
  DecodeConfig decode;
};

// "tiny" (tests), "small" (2 CPU cores, about an hour), "paper" (width 512, 512x512 codebooks).
TokenizerConfig preset(const std::string& name);

nlohmann::json to_json(const TokenizerConfig& c);
// Missing keys keep the preset's values; unknown keys are an error naming them.
TokenizerConfig config_from_json(const nlohmann::json& j, const std::string& source);

}  // namespace hoi::tokenizer

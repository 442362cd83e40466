#include "hoi/lm/t5_config.h"

#include <nlohmann/json.hpp>

#include "hoi/core/error.h"

namespace hoi::lm {

std::string T5Config::activation() const {
  // As transformers' T5Config: the part after "gated-", except that "gated-gelu" means the tanh
  // approximation ("gelu_new"); a plain "gelu" is the exact (erf) GELU. A stored dense_act_fn is
  // ignored there too.
  if (feed_forward_proj == "gated-gelu") return "gelu_new";
  return gated() ? feed_forward_proj.substr(6) : feed_forward_proj;
}

void T5Config::validate(const std::string& source) const {
  auto positive = [&](int64_t v, const char* name) {
    check(v > 0, source + ": '" + name + "' must be positive, got " + std::to_string(v));
  };
  positive(vocab_size, "vocab_size");
  positive(d_model, "d_model");
  positive(d_kv, "d_kv");
  positive(d_ff, "d_ff");
  positive(num_layers, "num_layers");
  positive(num_decoder_layers, "num_decoder_layers");
  positive(num_heads, "num_heads");
  check(relative_attention_num_buckets >= 4, source + ": 'relative_attention_num_buckets' must be at least 4, got " +
                                                 std::to_string(relative_attention_num_buckets));
  check(relative_attention_max_distance > relative_attention_num_buckets / 2,
        source + ": 'relative_attention_max_distance' must exceed half the bucket count");
  check(dropout_rate >= 0 && dropout_rate < 1, source + ": 'dropout_rate' must be in [0, 1)");
  check(layer_norm_epsilon > 0, source + ": 'layer_norm_epsilon' must be positive");
  const auto act = activation();
  check(act == "gelu_new" || act == "gelu" || act == "relu" || act == "silu",
        source + ": 'feed_forward_proj' \"" + feed_forward_proj +
            "\" is not supported; use gated-gelu, relu, gelu, gated-relu or gated-silu");
  for (auto [v, name] : {std::pair{pad_token_id, "pad_token_id"},
                         {eos_token_id, "eos_token_id"},
                         {decoder_start_token_id, "decoder_start_token_id"}})
    check(v >= 0 && v < vocab_size, source + ": '" + name + "' " + std::to_string(v) + " is outside the vocabulary");
}

T5Config t5_preset(const std::string& name) {
  T5Config c;
  if (name == "tiny") {
    c.vocab_size = 128;
    c.d_model = 32;
    c.d_kv = 8;
    c.d_ff = 64;
    c.num_layers = c.num_decoder_layers = 2;
    c.num_heads = 4;
  } else if (name == "small") {
    // Two CPU cores: ~25M parameters, a vocabulary for our own SentencePiece model (4k pieces,
    // 100 extra ids) plus the 1027 HOI tokens.
    c.vocab_size = 5248;
    c.d_model = 384;
    c.d_kv = 64;
    c.d_ff = 1024;
    c.num_layers = c.num_decoder_layers = 4;
    c.num_heads = 6;
  } else if (name == "mini") {
    // HOIGPT on one CPU core: ~10M parameters besides the embeddings; the vocabulary is set from
    // the text tokenizer (a few hundred caption pieces + 100 extra ids + the HOI tokens).
    c.vocab_size = 9000;
    c.d_model = 256;
    c.d_kv = 64;
    c.d_ff = 768;
    c.num_layers = c.num_decoder_layers = 3;
    c.num_heads = 4;
  } else if (name == "base") {
    // google/flan-t5-base
  } else {
    throw Error("unknown LM preset '" + name + "'; use tiny, mini, small or base");
  }
  return c;
}

std::vector<std::string> t5_preset_names() { return {"tiny", "mini", "small", "base"}; }

nlohmann::json to_hf_json(const T5Config& c) {
  nlohmann::json j;
  j["architectures"] = {"T5ForConditionalGeneration"};
  j["model_type"] = "t5";
  j["vocab_size"] = c.vocab_size;
  j["d_model"] = c.d_model;
  j["d_kv"] = c.d_kv;
  j["d_ff"] = c.d_ff;
  j["num_layers"] = c.num_layers;
  j["num_decoder_layers"] = c.num_decoder_layers;
  j["num_heads"] = c.num_heads;
  j["relative_attention_num_buckets"] = c.relative_attention_num_buckets;
  j["relative_attention_max_distance"] = c.relative_attention_max_distance;
  j["dropout_rate"] = c.dropout_rate;
  j["layer_norm_epsilon"] = c.layer_norm_epsilon;
  j["feed_forward_proj"] = c.feed_forward_proj;
  j["dense_act_fn"] = c.activation();
  j["is_gated_act"] = c.gated();
  j["tie_word_embeddings"] = c.tie_word_embeddings;
  j["pad_token_id"] = c.pad_token_id;
  j["eos_token_id"] = c.eos_token_id;
  j["decoder_start_token_id"] = c.decoder_start_token_id;
  j["initializer_factor"] = c.initializer_factor;
  j["is_encoder_decoder"] = true;
  j["use_cache"] = true;
  return j;
}

T5Config t5_config_from_hf_json(const nlohmann::json& j, const std::string& source) {
  check(j.is_object(), source + ": expected a JSON object");
  T5Config c;
  auto get_int = [&](const char* key, int64_t& out, bool required) {
    if (!j.contains(key) || j[key].is_null()) {
      check(!required, source + ": field '" + key + "' is missing; a T5 config.json needs it");
      return;
    }
    check(j[key].is_number_integer(), source + ": field '" + key + "' must be an integer");
    out = j[key].get<int64_t>();
  };
  get_int("vocab_size", c.vocab_size, true);
  get_int("d_model", c.d_model, true);
  get_int("d_kv", c.d_kv, true);
  get_int("d_ff", c.d_ff, true);
  get_int("num_layers", c.num_layers, true);
  c.num_decoder_layers = c.num_layers;
  get_int("num_decoder_layers", c.num_decoder_layers, false);
  get_int("num_heads", c.num_heads, true);
  get_int("relative_attention_num_buckets", c.relative_attention_num_buckets, false);
  get_int("relative_attention_max_distance", c.relative_attention_max_distance, false);
  get_int("pad_token_id", c.pad_token_id, false);
  get_int("eos_token_id", c.eos_token_id, false);
  get_int("decoder_start_token_id", c.decoder_start_token_id, false);
  auto get_num = [&](const char* key, double& out) {
    if (!j.contains(key) || j[key].is_null()) return;
    check(j[key].is_number(), source + ": field '" + key + "' must be a number");
    out = j[key].get<double>();
  };
  get_num("dropout_rate", c.dropout_rate);
  get_num("layer_norm_epsilon", c.layer_norm_epsilon);
  get_num("initializer_factor", c.initializer_factor);
  c.feed_forward_proj = "relu";
  if (j.contains("feed_forward_proj")) {
    check(j["feed_forward_proj"].is_string(), source + ": field 'feed_forward_proj' must be a string");
    c.feed_forward_proj = j["feed_forward_proj"].get<std::string>();
  }
  c.tie_word_embeddings = true;
  if (j.contains("tie_word_embeddings")) {
    check(j["tie_word_embeddings"].is_boolean(), source + ": field 'tie_word_embeddings' must be true or false");
    c.tie_word_embeddings = j["tie_word_embeddings"].get<bool>();
  }
  c.validate(source);
  return c;
}

}  // namespace hoi::lm

#include "hoi/tokenizer/config.h"

#include <cstdint>
#include <limits>
#include <set>
#include <type_traits>

#include "hoi/core/error.h"

namespace hoi::tokenizer {

const char* to_string(Variant v) {
  switch (v) {
    case Variant::decomposed: return "decomposed";
    case Variant::joint: return "joint";
    case Variant::separate: return "separate";
  }
  return "?";
}

Variant variant_from_string(const std::string& s) {
  if (s == "decomposed") return Variant::decomposed;
  if (s == "joint") return Variant::joint;
  if (s == "separate") return Variant::separate;
  throw Error("unknown tokenizer variant '" + s + "': choose decomposed, joint or separate");
}

TokenizerConfig preset(const std::string& name) {
  TokenizerConfig c;
  c.preset = name;
  if (name == "tiny") {
    c.model.width = 32;
    c.model.depth = 1;
    c.model.code_dim = 16;
    c.model.hand_codes = 32;
    c.model.object_codes = 32;
    c.model.pointnet_width = 32;
    c.model.points = 64;
    c.loss.geo_vertices = 48;
    c.train.steps = 200;
    c.train.batch = 8;
    c.train.window = 32;
    c.train.objects_per_batch = 2;
    c.train.lr = 2e-3;
    c.train.warmup = 20;
    c.train.val_every = 100;
    c.train.save_every = 100;
    c.train.log_every = 20;
    c.train.val_windows = 16;
  } else if (name == "small") {
    // the defaults above
  } else if (name == "paper") {
    c.model.width = 512;
    c.model.depth = 3;
    c.model.code_dim = 512;
    c.model.pointnet_width = 256;
    c.model.points = 1024;
    c.loss.geo_vertices = 778;
    c.loss.geo_frame_stride = 1;
    c.train.steps = 300000;
    c.train.lr = 2e-4;  // T2M-GPT's rate for its batch of 256
    c.train.batch = 256;
    c.train.objects_per_batch = 16;
    c.train.warmup = 1000;
    c.train.save_every = 5000;
    c.train.val_every = 5000;
  } else {
    throw Error("unknown tokenizer preset '" + name + "': choose tiny, small or paper");
  }
  return c;
}

namespace {

// One table of (key, member) pairs per struct drives both directions.
template <class S, class F>
void each_model(S& m, F&& f) {
  f("width", m.width);
  f("depth", m.depth);
  f("dilation_growth", m.dilation_growth);
  f("down_t", m.down_t);
  f("code_dim", m.code_dim);
  f("hand_codes", m.hand_codes);
  f("object_codes", m.object_codes);
  f("pointnet_width", m.pointnet_width);
  f("points", m.points);
  f("ema_decay", m.ema_decay);
  f("dead_ratio", m.dead_ratio);
  f("quantize", m.quantize);
  f("relative_hands", m.relative_hands);
  f("object_frame_hands", m.object_frame_hands);
  f("code_phases", m.code_phases);
}
template <class S, class F>
void each_loss(S& l, F&& f) {
  f("translation_weight", l.translation_weight);
  f("root_weight", l.root_weight);
  f("wrist_weight", l.wrist_weight);
  f("articulation_weight", l.articulation_weight);
  f("recon_velocity", l.recon_velocity);
  f("commit", l.commit);
  f("penetration", l.penetration);
  f("contact", l.contact);
  f("region", l.region);
  f("keypoint", l.keypoint);
  f("phi_m", l.phi_m);
  f("tau_m", l.tau_m);
  f("geo_vertices", l.geo_vertices);
  f("geo_frame_stride", l.geo_frame_stride);
  f("mask_prob", l.mask_prob);
  f("geo_start", l.geo_start);
  f("geo_ramp", l.geo_ramp);
  f("recon", l.recon);
  f("articulation_recon", l.articulation_recon);
}
template <class S, class F>
void each_train(S& t, F&& f) {
  f("steps", t.steps);
  f("batch", t.batch);
  f("window", t.window);
  f("objects_per_batch", t.objects_per_batch);
  f("lr", t.lr);
  f("sampling", t.sampling);
  f("weight_decay", t.weight_decay);
  f("warmup", t.warmup);
  f("min_lr_ratio", t.min_lr_ratio);
  f("clip", t.clip);
  f("val_every", t.val_every);
  f("save_every", t.save_every);
  f("log_every", t.log_every);
  f("val_windows", t.val_windows);
  f("seed", t.seed);
  f("freeze", t.freeze);
}

template <class S, class F>
void each_encode(S& e, F&& f) {
  f("search_sweeps", e.search_sweeps);
  f("search_candidates", e.search_candidates);
  f("search_penetration", e.search_penetration);
}

template <class S, class F>
void each_decode(S& d, F&& f) {
  f("refine_steps", d.refine_steps);
}

template <class S, class Each>
nlohmann::json write_section(const S& s, Each each) {
  nlohmann::json j = nlohmann::json::object();
  each(const_cast<S&>(s), [&](const char* k, auto& v) { j[k] = v; });
  return j;
}

template <class S, class Each>
void read_section(const nlohmann::json& j, S& s, Each each, const std::string& where) {
  if (!j.is_object()) throw Error(where + ": expected an object");
  std::set<std::string> known;
  each(s, [&](const char* k, auto& v) {
    known.insert(k);
    if (!j.contains(k)) return;
    try {
      using T = std::remove_reference_t<decltype(v)>;
      const auto& x = j.at(k);
      if constexpr (std::is_integral_v<T> && !std::is_same_v<T, bool>) {
        // nlohmann casts a float such as 1e300 to an int unchecked: whole numbers in T's range only.
        using Limits = std::numeric_limits<T>;
        bool fits = false;
        if (x.is_number_unsigned()) {
          fits = x.get<uint64_t>() <= static_cast<uint64_t>(Limits::max());
        } else if (x.is_number_integer()) {
          const int64_t i = x.get<int64_t>();
          fits = i >= static_cast<int64_t>(Limits::min()) &&
                 (i < 0 || static_cast<uint64_t>(i) <= static_cast<uint64_t>(Limits::max()));
        }
        if (!fits)
          throw Error(where + "." + k + ": must be a whole number of " + std::to_string(sizeof(T) * 8) + " bits");
      }
      v = x.get<T>();
    } catch (const Error&) {
      throw;
    } catch (const std::exception& e) {
      throw Error(where + "." + k + ": " + e.what());
    }
  });
  for (auto it = j.begin(); it != j.end(); ++it)
    if (!known.count(it.key())) throw Error(where + ": unknown key '" + it.key() + "'");
}

}  // namespace

nlohmann::json to_json(const TokenizerConfig& c) {
  nlohmann::json j;
  j["format"] = "hoigpt-tokenizer-1";
  j["preset"] = c.preset;
  j["variant"] = to_string(c.model.variant);
  j["model"] = write_section(c.model, [](auto& s, auto&& f) { each_model(s, f); });
  j["loss"] = write_section(c.loss, [](auto& s, auto&& f) { each_loss(s, f); });
  j["train"] = write_section(c.train, [](auto& s, auto&& f) { each_train(s, f); });
  j["encode"] = write_section(c.encode, [](auto& s, auto&& f) { each_encode(s, f); });
  j["decode"] = write_section(c.decode, [](auto& s, auto&& f) { each_decode(s, f); });
  return j;
}

TokenizerConfig config_from_json(const nlohmann::json& j, const std::string& source) {
  if (!j.is_object()) throw Error(source + ": the tokenizer config must be a JSON object");
  // A text field, or `fallback` when absent; another type is an error naming the key.
  auto text = [&](const char* key, const std::string& fallback) {
    if (!j.contains(key)) return fallback;
    check(j.at(key).is_string(), source + ": '" + key + "' must be a string");
    return j.at(key).get<std::string>();
  };
  if (text("format", "") != "hoigpt-tokenizer-1")
    throw Error(source + ": not a hoigpt tokenizer config (format must be \"hoigpt-tokenizer-1\")");
  TokenizerConfig c = preset(text("preset", "small"));
  if (j.contains("variant")) c.model.variant = variant_from_string(text("variant", ""));
  if (j.contains("model"))
    read_section(
        j.at("model"), c.model, [](auto& s, auto&& f) { each_model(s, f); }, source + ": model");
  if (j.contains("loss"))
    read_section(
        j.at("loss"), c.loss, [](auto& s, auto&& f) { each_loss(s, f); }, source + ": loss");
  if (j.contains("train"))
    read_section(
        j.at("train"), c.train, [](auto& s, auto&& f) { each_train(s, f); }, source + ": train");
  if (j.contains("encode"))
    read_section(
        j.at("encode"), c.encode, [](auto& s, auto&& f) { each_encode(s, f); }, source + ": encode");
  check(c.encode.search_sweeps >= 0 && c.encode.search_candidates > 0 && c.encode.search_penetration >= 0,
        source +
            ": encode.search_sweeps must be 0 (nearest codes) or more, encode.search_candidates positive and "
            "encode.search_penetration 0 (off) or more");
  if (j.contains("decode"))
    read_section(
        j.at("decode"), c.decode, [](auto& s, auto&& f) { each_decode(s, f); }, source + ": decode");
  check(c.decode.refine_steps >= 0, source + ": decode.refine_steps must be 0 (off) or a positive number of steps");
  const auto& m = c.model;
  check(m.width > 0 && m.depth > 0 && m.code_dim > 0 && m.down_t >= 0 && m.down_t <= 4 && m.hand_codes > 1 &&
            m.object_codes > 1 && m.points > 0 && m.ema_decay > 0 && m.ema_decay < 1,
        source + ": model sizes must be positive (down_t 0..4, codebooks of 2+ codes, 0 < ema_decay < 1)");
  check(m.code_phases >= 0 && (m.code_phases == 0 || c.model.variant == Variant::decomposed),
        source + ": model.code_phases must be 0 (off) or a positive count, and needs the decomposed variant");
  check(c.loss.wrist_weight >= 0, source + ": loss.wrist_weight must be 0 (root_weight's) or a positive weight");
  check(c.loss.articulation_weight >= 0,
        source + ": loss.articulation_weight must be 0 (root_weight's) or a positive weight");
  check(c.train.freeze == "none" ||
            ((c.train.freeze == "hands" || c.train.freeze == "encoders") && c.model.variant == Variant::decomposed),
        source + ": train.freeze must be \"none\", or \"hands\" or \"encoders\" with the decomposed variant");
  check(c.loss.keypoint >= 0, source + ": loss.keypoint must be 0 (off) or a positive weight");
  check(c.loss.recon == "l1" || c.loss.recon == "smooth_l1", source + ": loss.recon must be \"l1\" or \"smooth_l1\"");
  const auto& ar = c.loss.articulation_recon;
  check(ar.empty() || ar == "l1" || ar == "smooth_l1" || ar == "l2",
        source + ": loss.articulation_recon must be \"\" (recon's), \"l1\", \"smooth_l1\" or \"l2\"");
  check(c.train.sampling == "sequence" || c.train.sampling == "frame",
        source + ": train.sampling must be \"sequence\" (each sequence equally likely) or \"frame\" (by length)");
  check(c.train.window % m.frames_per_code() == 0,
        source + ": train.window must be a multiple of " + std::to_string(m.frames_per_code()) + " frames");
  return c;
}

}  // namespace hoi::tokenizer

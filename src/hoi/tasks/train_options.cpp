// LmTrainOptions: validation with the flag that fixes each bad value, and the JSON form a run
// keeps in its model folder.
#include <nlohmann/json.hpp>

#include <cmath>
#include <sstream>
#include <string>

#include "hoi/core/error.h"
#include "hoi/tasks/trainer.h"

namespace hoi::tasks {

namespace {

std::string number_text(double v) {
  std::ostringstream s;
  s << v;
  return s.str();
}

}  // namespace

void LmTrainOptions::validate() const {
  const std::string p = "lm train: ";
  check(stage == "pretrain" || stage == "instruct", p + "--stage must be pretrain or instruct (got '" + stage + "')");
  // The upper ends only catch what no run means (a mistyped or overflowed number: CLI11 reads one past int64 as
  // its largest value).
  constexpr int64_t kManySteps = 1000000000, kManyExamples = 1000000;
  auto within = [&](int64_t v, int64_t min, int64_t max, const std::string& flag, const std::string& what) {
    check(v >= min && v <= max,
          p + flag + " must be " + what + ", at most " + std::to_string(max) + " (got " + std::to_string(v) + ")");
  };
  within(steps, 1, kManySteps, "--steps", "at least 1");
  within(batch, 1, kManyExamples, "--batch", "at least 1 example");
  within(warmup, 0, kManySteps, "--warmup", "0 (none) or a number of steps");
  within(log_every, 1, kManySteps, "--log-every", "at least 1 step");
  within(val_every, 1, kManySteps, "--val-every", "at least 1 step");
  within(save_every, 1, kManySteps, "--save-every", "at least 1 step");
  within(val_examples, 0, kManyExamples, "--val-examples", "0 (no validation losses) or a number of examples per kind");
  within(val_rprecision, 0, kManyExamples, "--val-rprecision", "0 (off) or a number of sequences");
  within(stop_after, 0, kManySteps, "--stop-after", "0 (run to the end) or a number of steps");
  check(std::isfinite(lr) && lr > 0, p + "--lr must be a positive learning rate (got " + number_text(lr) + ")");
  check(min_lr_ratio >= 0 && min_lr_ratio <= 1,
        p + "--min-lr-ratio must be between 0 and 1, a share of --lr (got " + number_text(min_lr_ratio) + ")");
  check(std::isfinite(clip) && clip >= 0,
        p + "--clip must be 0 (off) or a positive gradient norm (got " + number_text(clip) + ")");
  check(std::isfinite(weight_decay) && weight_decay >= 0,
        p + "--weight-decay must be 0 (off) or positive (got " + number_text(weight_decay) + ")");
  check(examples.length_prob >= 0 && examples.length_prob <= 1,
        p + "--length-prob must be between 0 and 1 (got " + number_text(examples.length_prob) + ")");
  check(examples.null_prompt_prob >= 0 && examples.null_prompt_prob <= 1,
        p + "--null-prompt-prob must be between 0 and 1 (got " + number_text(examples.null_prompt_prob) + ")");
  check(loss_per == "token" || loss_per == "example",
        p + "--loss-per must be token or example (got '" + loss_per + "')");
  check(decoder_noise >= 0 && decoder_noise < 1,
        p + "--decoder-noise must be in [0, 1), a share of the HOI code inputs (got " + number_text(decoder_noise) + ")");
  examples.spans.validate();
  double total = 0;
  for (const auto& [kind, w] : mixture.weights) {
    check(std::isfinite(w) && w >= 0,
          p + "--mixture weight of " + kind_name(kind) + " must be 0 or positive (got " + number_text(w) + ")");
    total += w;
  }
  check(mixture.weights.empty() || total > 0, p + "--mixture gives every kind weight 0; give one a positive weight");
}

Mixture LmTrainOptions::resolved_mixture() const {
  if (!mixture.weights.empty()) return mixture;
  return stage == "pretrain" ? Mixture::pretrain() : Mixture::instruct();
}

nlohmann::json LmTrainOptions::to_json() const {
  return {{"stage", stage},
          {"steps", steps},
          {"batch", batch},
          {"lr", lr},
          {"warmup", warmup},
          {"min_lr_ratio", min_lr_ratio},
          {"clip", clip},
          {"weight_decay", weight_decay},
          {"seed", seed},
          {"loss_per", loss_per},
          {"decoder_noise", decoder_noise},
          {"task_batches", task_batches},
          {"mixture", nlohmann::json::parse(resolved_mixture().to_json_text())},
          {"examples",
           {{"held_out_templates", examples.held_out_templates},
            {"length_prob", examples.length_prob},
            {"null_prompt_prob", examples.null_prompt_prob},
            {"noise_density", examples.spans.noise_density},
            {"mean_span", examples.spans.mean_span}}},
          {"log_every", log_every},
          {"val_every", val_every},
          {"save_every", save_every},
          {"val_examples", val_examples},
          {"val_rprecision", val_rprecision},
          {"evaluator", evaluator},
          {"data", data}};
}

LmTrainOptions LmTrainOptions::from_json(const nlohmann::json& j, const std::string& source) {
  check(j.is_object(), source + ": the LM training options must be a JSON object");
  LmTrainOptions o;
  auto integer = [&](const nlohmann::json& v, const std::string& k, int64_t& field) {
    check(v.is_number_integer(), source + ": '" + k + "' must be an integer");
    field = v.get<int64_t>();
  };
  auto text = [&](const nlohmann::json& v, const std::string& k, std::string& field) {
    check(v.is_string(), source + ": '" + k + "' must be a string");
    field = v.get<std::string>();
  };
  auto number = [&](const nlohmann::json& v, const std::string& k, double& field) {
    check(v.is_number(), source + ": '" + k + "' must be a number");
    field = v.get<double>();
  };
  for (auto it = j.begin(); it != j.end(); ++it) {
    const auto& k = it.key();
    const auto& v = *it;
    if (k == "stage")
      text(v, k, o.stage);
    else if (k == "evaluator")
      text(v, k, o.evaluator);
    else if (k == "data")
      text(v, k, o.data);
    else if (k == "loss_per")
      text(v, k, o.loss_per);
    else if (k == "steps")
      integer(v, k, o.steps);
    else if (k == "batch")
      integer(v, k, o.batch);
    else if (k == "warmup")
      integer(v, k, o.warmup);
    else if (k == "log_every")
      integer(v, k, o.log_every);
    else if (k == "val_every")
      integer(v, k, o.val_every);
    else if (k == "save_every")
      integer(v, k, o.save_every);
    else if (k == "val_examples")
      integer(v, k, o.val_examples);
    else if (k == "val_rprecision")
      integer(v, k, o.val_rprecision);
    else if (k == "lr")
      number(v, k, o.lr);
    else if (k == "min_lr_ratio")
      number(v, k, o.min_lr_ratio);
    else if (k == "clip")
      number(v, k, o.clip);
    else if (k == "weight_decay")
      number(v, k, o.weight_decay);
    else if (k == "decoder_noise")
      number(v, k, o.decoder_noise);
    else if (k == "task_batches") {
      check(v.is_boolean(), source + ": 'task_batches' must be true or false");
      o.task_batches = v.get<bool>();
    }
    else if (k == "seed") {
      check(v.is_number_unsigned(), source + ": 'seed' must be a non-negative integer");
      o.seed = v.get<uint64_t>();
    } else if (k == "mixture") {
      check(v.is_object(),
            source + ": 'mixture' must be an object of kind weights, e.g. {\"t2hoi\": 0.5, \"hoi2t\": 0.5}");
      o.mixture = Mixture::from_json_text(v.dump(), source + ": 'mixture'");
    } else if (k == "examples") {
      check(v.is_object(), source + ": 'examples' must be an object");
      for (auto e = v.begin(); e != v.end(); ++e) {
        const std::string ek = "examples." + e.key();
        if (e.key() == "held_out_templates") {
          check(e->is_boolean(), source + ": '" + ek + "' must be true or false");
          o.examples.held_out_templates = e->get<bool>();
        } else if (e.key() == "length_prob")
          number(*e, ek, o.examples.length_prob);
        else if (e.key() == "null_prompt_prob")
          number(*e, ek, o.examples.null_prompt_prob);
        else if (e.key() == "noise_density")
          number(*e, ek, o.examples.spans.noise_density);
        else if (e.key() == "mean_span")
          number(*e, ek, o.examples.spans.mean_span);
        else
          throw Error(source + ": unknown key '" + ek +
                      "' (held_out_templates, length_prob, null_prompt_prob, noise_density, mean_span)");
      }
    } else {
      throw Error(source + ": unknown LM training key '" + k + "'");
    }
  }
  try {
    o.validate();
  } catch (const Error& e) {
    throw Error(source + ": " + e.what());
  }
  return o;
}

}  // namespace hoi::tasks

#include "hoi/importers/common.h"

#include <ATen/ATen.h>
#include <nlohmann/json.hpp>

#include <filesystem>

#include "hoi/core/error.h"
#include "hoi/core/json_file.h"
#include "hoi/hand/hand_model.h"
#include "hoi/hand/mano_hand.h"
#include "hoi/importers/world_frame.h"
#include "hoi/measure/contact.h"

namespace hoi::importers {

namespace fs = std::filesystem;

ReleaseObject import_release_object(const objects::ImportOptions& options, const std::string& dataset,
                                    std::vector<std::string>& warnings) {
  auto result = objects::import_object(options);
  for (const auto& w : result.warnings) warnings.push_back(w);
  fs::create_directories(fs::path(dataset) / "objects");
  objects::save_user_object((fs::path(dataset) / "objects" / (options.name + ".safetensors")).string(),
                            *result.object, result.metadata);
  ReleaseObject r;
  r.object = result.object;
  r.file_rotation = torch::empty({3, 3});
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r.file_rotation[i][j] = result.file_rotation.m[i][j];
  r.file_offset = torch::tensor({result.file_offset.x, result.file_offset.y, result.file_offset.z});
  return r;
}

data::HoiSequence place_in_world(const CapturedSequence& c, const torch::Tensor& W, const ReleaseObject& o,
                                 const std::string& source) {
  const int64_t T = c.R.size(0);
  for (const auto& h : c.hands)
    check(h.rotations.size(0) == T && h.wrist.size(0) == T,
          source + ": the hands have " + std::to_string(h.rotations.size(0)) + " frames, the object " +
              std::to_string(T));
  // Object: x_world = R x_file + t and x_file = F^T (x_canonical - offset).
  auto RFt = torch::matmul(c.R.to(torch::kFloat), o.file_rotation.transpose(0, 1));
  auto R = torch::matmul(W, RFt).contiguous();
  auto t = torch::matmul(c.t.to(torch::kFloat) - torch::matmul(RFt, o.file_offset), W.transpose(0, 1)).contiguous();
  HandTrack hands[2];
  for (int s = 0; s < 2; ++s) {
    hands[s].rotations = c.hands[s].rotations.to(torch::kFloat).clone();
    hands[s].rotations.select(1, 0).copy_(torch::matmul(W, hands[s].rotations.select(1, 0)));
    hands[s].wrist = torch::matmul(c.hands[s].wrist.to(torch::kFloat), W.transpose(0, 1));
  }
  auto angle = c.angle.to(torch::kFloat).contiguous();
  const auto lift = torch::tensor({0.f, 0.f, static_cast<float>(-lowest_point(*o.object, angle, R, t))});
  auto seq = data::HoiSequence::from_components(hands[0].rotations, hands[0].wrist + lift, hands[1].rotations,
                                                hands[1].wrist + lift, angle, R, t + lift, o.object->name(), c.fps);
  if (std::abs(c.fps - 20.0) > 1e-9) seq = seq.resampled(20.0);
  seq.validate(source);
  return seq;
}

ContactHands ContactHands::load(const std::string& mano_dir) {
  ContactHands h;
  if (mano_dir.empty()) {
    h.left = hand::load_chosen_hand(Side::kLeft);
    h.right = hand::load_chosen_hand(Side::kRight);
  } else {  // anchored at the wrist: the sequences' hand translations are wrist positions
    const auto anchor = hand::ManoHandModel::Anchor::kWrist;
    h.left = hand::ManoHandModel::load(hand::mano_file(mano_dir, Side::kLeft), Side::kLeft, anchor);
    h.right = hand::ManoHandModel::load(hand::mano_file(mano_dir, Side::kRight), Side::kRight, anchor);
  }
  return h;
}

std::array<bool, 2> measure_contact(const data::HoiSequence& seq, const objects::Object& object,
                                    const ContactHands& hands) {
  auto posed = measure::pose_sequence(seq, *hands.left, *hands.right);
  auto m = measure::measure_frames(posed, object);
  return {m.contact[0].any().item<bool>(), m.contact[1].any().item<bool>()};
}

data::SequenceInfo release_info(const std::string& source, const std::string& subject, const std::string& name,
                                const std::string& split, const std::string& action, std::vector<std::string> captions,
                                std::array<bool, 2> contact, int64_t n_frames) {
  data::SequenceInfo info;
  info.id = subject + "_" + name;
  info.split = split;
  info.captions = std::move(captions);
  data::ActionSpan span;
  span.name = action;
  if (contact[0]) span.hands.push_back("left");
  if (contact[1]) span.hands.push_back("right");
  span.start = 0;
  span.end = n_frames;
  info.actions.push_back(span);
  info.contact_left = contact[0];
  info.contact_right = contact[1];
  info.extra["source"] = source;
  info.extra[source + "_sequence"] = subject + "/" + name;
  info.extra["subject"] = subject;
  return info;
}

std::string display_name(const std::string& object) {
  static const std::map<std::string, std::string> names = {
      {"capsulemachine", "capsule machine"}, {"espressomachine", "espresso machine"}, {"waffleiron", "waffle iron"},
      {"ketchup", "ketchup bottle"},         {"waterbottle", "water bottle"},         {"wineglass", "wine glass"},
      {"fryingpan", "frying pan"},           {"stanfordbunny", "bunny"},              {"lightbulb", "light bulb"},
      {"alarmclock", "alarm clock"},         {"coffeemug", "coffee mug"},             {"cubelarge", "large cube"},
      {"cubemedium", "medium cube"},         {"cubesmall", "small cube"},             {"cylinderlarge", "large cylinder"},
      {"cylindermedium", "medium cylinder"}, {"cylindersmall", "small cylinder"},     {"spherelarge", "large sphere"},
      {"spheremedium", "medium sphere"},     {"spheresmall", "small sphere"},         {"gamecontroller", "game controller"},
      {"piggybank", "piggy bank"},             {"pyramidlarge", "large pyramid"},
      {"pyramidmedium", "medium pyramid"},   {"pyramidsmall", "small pyramid"},
      {"toruslarge", "large torus"},         {"torusmedium", "medium torus"},         {"torussmall", "small torus"}};
  auto it = names.find(object);
  return it == names.end() ? object : it->second;
}

CaptionSubject CaptionSubject::of(bool left, bool right) {
  CaptionSubject s;
  s.one = left != right;
  s.who = left && right ? "Both hands" : left ? "The left hand" : right ? "The right hand" : "The hands";
  return s;
}

SplitFile SplitFile::read(const std::string& path) {
  SplitFile s;
  if (path.empty()) return s;
  const auto j = read_json_file(path);
  check(j.is_object(), "'" + path + "': a split file is a JSON object {\"train\": [...], \"val\": [...], \"test\": [...]}");
  for (auto it = j.begin(); it != j.end(); ++it) {
    check(it.key() == "train" || it.key() == "val" || it.key() == "test",
          "'" + path + "': unknown split '" + it.key() + "'; use train, val and test");
    check(it->is_array(), "'" + path + "': '" + it.key() + "' must be a list of \"<subject>/<sequence>\" or "
                                                            "\"<subject>\" names");
    for (const auto& e : *it) {
      check(e.is_string(), "'" + path + "': '" + it.key() + "' holds an entry that is not a string");
      s.of_[e.get<std::string>()] = it.key();
    }
  }
  return s;
}

std::string SplitFile::split(const std::string& subject, const std::string& sequence) const {
  if (auto it = of_.find(subject + "/" + sequence); it != of_.end()) return it->second;
  if (auto it = of_.find(subject); it != of_.end()) return it->second;
  return "train";
}

void check_new_dataset(const std::string& dir, const std::string& command) {
  check(!dir.empty(), command + ": --out DATASET is required");
  std::error_code ec;
  check(!fs::exists(fs::path(dir) / "manifest.jsonl", ec),
        command + ": '" + dir + "' already holds a dataset; choose another --out or remove it");
}

}  // namespace hoi::importers

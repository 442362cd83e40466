// Helpers the test files share: the message of an expected hoi::Error, and the WebXR hand
// models with a skip when `make setup` has not fetched them.
#pragma once
#include <gtest/gtest.h>

#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>

#include "hoi/core/assets.h"
#include "hoi/core/error.h"
#include "hoi/hand/hand_model.h"

namespace hoi::test_support {

// The message of the hoi::Error `fn` throws, or "" when it throws none.
inline std::string message_of(const std::function<void()>& fn) {
  try {
    fn();
  } catch (const hoi::Error& e) {
    return e.what();
  }
  return "";
}

inline bool have_webxr_assets() {
  const auto dir = std::filesystem::path(hoi::assets_dir()) / "hand";
  return std::filesystem::exists(dir / "right.glb") && std::filesystem::exists(dir / "left.glb");
}

// The WebXR hand of `side`, loaded once per test process.
inline const hoi::hand::HandModel& webxr(hoi::hand::Side side) {
  static std::map<hoi::hand::Side, std::unique_ptr<hoi::hand::HandModel>> models;
  auto& m = models[side];
  if (!m) m = hoi::hand::load_hand_model("webxr", side);
  return *m;
}

}  // namespace hoi::test_support

#define REQUIRE_WEBXR_ASSETS()                \
  if (!hoi::test_support::have_webxr_assets()) \
  GTEST_SKIP() << "WebXR hand assets missing: run `make setup`"

// Helpers the test files share: the message of an expected hoi::Error, the WebXR hand models
// with a skip when `make setup` has not fetched them, and scratch folders that go away.
#pragma once
#include <gtest/gtest.h>

#include <unistd.h>
#include <algorithm>
#include <cstdlib>
#include <filesystem>
#include <functional>
#include <map>
#include <memory>
#include <string>
#include <system_error>
#include <vector>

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

// /usr/bin/python3, else the python3 on PATH, when it has numpy; "" when neither does.
inline std::string python_with_numpy() {
  for (const char* p : {"/usr/bin/python3", "python3"})
    if (std::system((std::string(p) + " -c 'import numpy' >/dev/null 2>&1").c_str()) == 0) return p;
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

// This process's scratch folder for `tag`, `<temp>/hoigpt_test_<tag>_<pid>`, created on first use
// and removed with everything in it when the process exits normally (a crash leaves it behind
// for inspection, as does HOIGPT_KEEP_TEST_FILES=1).
inline std::filesystem::path scratch_root(const std::string& tag) {
  struct Roots {
    std::vector<std::filesystem::path> paths;
    ~Roots() {
      if (const char* keep = std::getenv("HOIGPT_KEEP_TEST_FILES"); keep && std::string(keep) == "1") return;
      std::error_code ec;
      for (const auto& p : paths) std::filesystem::remove_all(p, ec);
    }
  };
  static Roots roots;
  auto root = std::filesystem::temp_directory_path() / ("hoigpt_test_" + tag + "_" + std::to_string(::getpid()));
  if (std::find(roots.paths.begin(), roots.paths.end(), root) == roots.paths.end()) roots.paths.push_back(root);
  std::filesystem::create_directories(root);
  return root;
}

// An empty folder `name` under scratch_root(tag).
inline std::filesystem::path scratch_dir(const std::string& tag, const std::string& name) {
  auto d = scratch_root(tag) / name;
  std::filesystem::remove_all(d);
  std::filesystem::create_directories(d);
  return d;
}

}  // namespace hoi::test_support

#define REQUIRE_WEBXR_ASSETS() \
  if (!hoi::test_support::have_webxr_assets()) GTEST_SKIP() << "WebXR hand assets missing: run `make setup`"

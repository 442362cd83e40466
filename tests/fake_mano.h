// A well-formed MANO model with random contents, for the tests that need MANO's arrays (MANO
// itself cannot be shipped).
#pragma once

#include <torch/torch.h>

#include <map>
#include <string>

#include "hoi/hand/mano_hand.h"
#include "hoi/hand/topology.h"

namespace hoi::test_support {

// A well-formed MANO file with random contents on a hand-like skeleton (fingers along -x).
inline std::map<std::string, torch::Tensor> fake_mano_arrays() {
  using namespace hoi::hand;
  torch::manual_seed(7);
  const int64_t V = 778;
  auto skeleton =
      torch::tensor({{0.095f, 0.006f, 0.006f},  // wrist
                     {0.007f, 0.001f, 0.027f},   {-0.025f, 0.005f, 0.029f},  {-0.047f, 0.004f, 0.029f},
                     {0.001f, 0.005f, 0.003f},   {-0.030f, 0.007f, -0.003f}, {-0.053f, 0.006f, -0.007f},
                     {0.027f, -0.004f, -0.037f}, {0.010f, -0.003f, -0.050f}, {-0.006f, -0.004f, -0.060f},
                     {0.014f, 0.002f, -0.020f},  {-0.014f, 0.004f, -0.026f}, {-0.038f, 0.003f, -0.033f},
                     {0.072f, -0.009f, 0.032f},  {0.052f, -0.008f, 0.056f},  {0.030f, -0.014f, 0.070f},
                     {0.010f, -0.016f, 0.080f},  {-0.070f, 0.003f, 0.028f},  {-0.077f, 0.005f, -0.009f},
                     {-0.060f, 0.002f, -0.038f}, {-0.024f, -0.004f, -0.066f}});  // [21, 3] a MANO-like right hand
  auto v = torch::randn({V, 3}) * 0.03;                                          // [778, 3]
  v.narrow(0, 0, 16).copy_(skeleton.narrow(0, 0, 16));
  const auto& tips = ManoHandModel::tip_vertices();
  for (int i = 0; i < kNumTips; ++i) v[tips[static_cast<size_t>(i)]].copy_(skeleton[kNumJoints + i]);
  auto jreg = torch::zeros({16, V});
  for (int j = 0; j < 16; ++j) jreg[j][j] = 1;
  auto w = torch::rand({V, 16}).pow(4);
  w = w / w.sum(1, true);
  auto kintree = torch::empty({2, 16}, torch::kLong);
  for (int j = 0; j < 16; ++j) {
    kintree[0][j] = j == 0 ? int64_t{4294967295} : int64_t{mano_parents()[static_cast<size_t>(j)]};
    kintree[1][j] = j;
  }
  return {{"v_template", v},
          {"shapedirs", torch::randn({V, 3, 10}, torch::kDouble) * 0.01},
          {"posedirs", torch::randn({V, 3, 135}) * 0.01},
          {"J_regressor", jreg},
          {"weights", w},
          {"kintree_table", kintree},
          {"f", torch::randint(0, V, {1538, 3}, torch::kInt)},
          {"hands_components", torch::randn({45, 45})},
          {"hands_mean", torch::randn({45}) * 0.1}};
}

// The same model mirrored in x: a left hand (fingers along +x), faces turned to stay outward.
inline std::map<std::string, torch::Tensor> fake_mano_arrays_left() {
  auto a = fake_mano_arrays();
  a["v_template"] = a["v_template"] * torch::tensor({-1.f, 1.f, 1.f});
  for (const char* k : {"shapedirs", "posedirs"}) {
    auto t = a[k].clone();
    t.select(1, 0).neg_();
    a[k] = t;
  }
  a["f"] = a["f"].index_select(1, torch::tensor({0, 2, 1}));
  return a;
}

}  // namespace hoi::test_support

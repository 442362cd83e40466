// Forward kinematics and linear blend skinning (skinning.h). MANO's order lets the tree be walked
// level by level: joint 1 + 3c + k is link k of chain c, so each level is one batched matmul.
#include "hoi/hand/skinning.h"

#include <vector>

#include "hoi/hand/hand_model.h"
#include "hoi/hand/topology.h"

namespace hoi::hand {
namespace {

torch::Tensor batched(const torch::Tensor& x, int64_t rank) {
  return x.dim() == rank ? x.unsqueeze(0) : x;  // [1, ...] or unchanged [B, ...]
}

}  // namespace

Kinematics forward_kinematics(const torch::Tensor& rotations, const torch::Tensor& rest_joints) {
  const int64_t B = rotations.size(0);
  auto J = batched(rest_joints, 2);                                    // [B|1, 16, 3]
  auto R0 = rotations.select(1, 0);                                    // [B, 3, 3]
  auto t0 = J.select(1, 0).expand({B, 3});                             // [B, 3]
  auto chain_R = rotations.narrow(1, 1, 15).reshape({B, 5, 3, 3, 3});  // [B, chain, link, 3, 3]
  auto chain_J = J.narrow(1, 1, 15).reshape({J.size(0), 5, 3, 3});     // [B|1, chain, link, 3]

  auto parent_R = R0.unsqueeze(1);    // [B, 1, 3, 3]
  auto parent_t = t0.unsqueeze(1);    // [B, 1, 3]
  auto parent_J = J.narrow(1, 0, 1);  // [B|1, 1, 3]
  std::vector<torch::Tensor> level_R, level_t;
  for (int64_t k = 0; k < 3; ++k) {
    auto Jk = chain_J.select(2, k);                                                           // [B|1, 5, 3]
    auto tk = torch::matmul(parent_R, (Jk - parent_J).unsqueeze(-1)).squeeze(-1) + parent_t;  // [B, 5, 3]
    auto Rk = torch::matmul(parent_R, chain_R.select(2, k));                                  // [B, 5, 3, 3]
    level_R.push_back(Rk);
    level_t.push_back(tk);
    parent_R = Rk;
    parent_t = tk;
    parent_J = Jk;
  }
  Kinematics fk;
  fk.rotations = torch::cat({R0.unsqueeze(1), torch::stack(level_R, 2).reshape({B, 15, 3, 3})},
                            1);  // [B, 16, 3, 3]
  fk.positions = torch::cat({t0.unsqueeze(1), torch::stack(level_t, 2).reshape({B, 15, 3})},
                            1);  // [B, 16, 3]
  return fk;
}

torch::Tensor skin_vertices(const Kinematics& fk, const torch::Tensor& rest_joints, const torch::Tensor& rest_vertices,
                            const torch::Tensor& weights) {
  const int64_t B = fk.rotations.size(0);
  const int64_t V = weights.size(0);
  auto J = batched(rest_joints, 2);  // [B|1, 16, 3]
  // A_j = G_j T(-J_j) = [R_j | p_j - R_j J_j]
  auto offset = fk.positions - torch::matmul(fk.rotations, J.unsqueeze(-1)).squeeze(-1);  // [B, 16, 3]
  auto A = torch::cat({fk.rotations, offset.unsqueeze(-1)}, -1);                          // [B, 16, 3, 4]
  // One GEMM for all frames (a broadcast batched matmul is ~40x slower on CPU).
  auto T = torch::mm(weights, A.permute({1, 0, 2, 3}).reshape({kNumJoints, B * 12}))
               .reshape({V, B, 3, 4});  // [V, B, 3, 4] blended transform per vertex and frame
  auto P = batched(rest_vertices, 2).permute({1, 0, 2}).unsqueeze(-2);  // [V, B|1, 1, 3]
  auto out = T.select(-1, 3) + T.select(-1, 0) * P.select(-1, 0) + T.select(-1, 1) * P.select(-1, 1) +
             T.select(-1, 2) * P.select(-1, 2);  // [V, B, 3]
  return out.permute({1, 0, 2});                 // [B, V, 3]
}

torch::Tensor attach_tips(const Kinematics& fk, const torch::Tensor& rest_joints, const torch::Tensor& rest_tips) {
  auto J = batched(rest_joints, 2);  // [B|1, 16, 3]
  std::vector<torch::Tensor> R, p, Jp;
  for (int j : tip_parents()) {
    R.push_back(fk.rotations.select(1, j));
    p.push_back(fk.positions.select(1, j));
    Jp.push_back(J.select(1, j));
  }
  auto local = batched(rest_tips, 2) - torch::stack(Jp, 1);                                        // [B|1, 5, 3]
  return torch::matmul(torch::stack(R, 1), local.unsqueeze(-1)).squeeze(-1) + torch::stack(p, 1);  // [B, 5, 3]
}

void add_translation(HandOutput& out, const torch::Tensor& translation) {
  if (!translation.defined()) return;
  auto t = translation.to(out.vertices.options()).reshape({-1, 1, 3});  // [B, 1, 3]
  out.vertices = out.vertices + t;
  out.joints = out.joints + t;
  out.keypoints = out.keypoints + t;
}

}  // namespace hoi::hand

#include "hoi/data/frame_pose.h"

#include <torch/torch.h>

#include "hoi/core/error.h"
#include "hoi/data/hoi_sequence.h"
#include "hoi/geometry/rotation.h"

namespace hoi::data {

FramePose split_frames(const torch::Tensor& f) {
  namespace L = layout;
  check(f.dim() == 2 && f.size(1) == L::kFrameDim, "split_frames: expects frames [N, 208], got " + c10::str(f.sizes()));
  FramePose p;
  for (int s = 0; s < 2; ++s) {
    const int64_t o = s == 0 ? L::kLeft : L::kRight;
    p.hand_rot[s] = geometry::rot6d_to_matrix(f.narrow(1, o, L::kHandTrans).reshape({-1, L::kJoints, 6}));
    p.hand_trans[s] = f.narrow(1, o + L::kHandTrans, 3);
  }
  p.angle = f.select(1, L::kObject);
  p.rot = geometry::rot6d_to_matrix(f.narrow(1, L::kObject + 1, 6));
  p.trans = f.narrow(1, L::kObject + 7, 3);
  return p;
}

}  // namespace hoi::data

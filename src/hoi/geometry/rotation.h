// Rotation representations for HOI sequences and model outputs, batched over any leading
// dimensions and differentiable (LibTorch). Conventions:
//  - axis-angle [...,3]: direction = axis, norm = angle in radians;
//  - quaternion [...,4] as (w, x, y, z), unit norm; matrix_to_quaternion returns w >= 0;
//  - matrix [...,3,3] acts on column vectors (x' = R x);
//  - 6D [...,6]: the first two COLUMNS of R, flattened row by row:
//    (R00, R01, R10, R11, R20, R21) (DESIGN §5, HOIGPT's layout).
#pragma once
#include <torch/types.h>

namespace hoi::geometry {

torch::Tensor axis_angle_to_matrix(const torch::Tensor& aa);                        // [...,3] -> [...,3,3]
torch::Tensor matrix_to_axis_angle(const torch::Tensor& R);                         // [...,3,3] -> [...,3]
torch::Tensor quaternion_to_matrix(const torch::Tensor& q);                         // [...,4] -> [...,3,3]
torch::Tensor matrix_to_quaternion(const torch::Tensor& R);                         // [...,3,3] -> [...,4]
torch::Tensor axis_angle_to_quaternion(const torch::Tensor& aa);                    // [...,3] -> [...,4]
torch::Tensor quaternion_to_axis_angle(const torch::Tensor& q);                     // [...,4] -> [...,3]
torch::Tensor quaternion_multiply(const torch::Tensor& a, const torch::Tensor& b);  // Hamilton
torch::Tensor matrix_to_rot6d(const torch::Tensor& R);                              // [...,3,3] -> [...,6]
// Gram-Schmidt: the nearest rotation whose first column is along the first 6D column.
torch::Tensor rot6d_to_matrix(const torch::Tensor& r6);  // [...,6] -> [...,3,3]

// Spherical interpolation between unit quaternions (shortest arc); t broadcasts ([...] or scalar).
torch::Tensor quaternion_slerp(const torch::Tensor& q0, const torch::Tensor& q1, const torch::Tensor& t);
// Spherical interpolation between rotation matrices, via quaternions.
torch::Tensor matrix_slerp(const torch::Tensor& R0, const torch::Tensor& R1, const torch::Tensor& t);

// Rigid transforms as 4x4 homogeneous matrices [...,4,4].
torch::Tensor make_transform(const torch::Tensor& R, const torch::Tensor& t);  // [...,3,3],[...,3]
torch::Tensor invert_transform(const torch::Tensor& T);                        // rigid inverse
// Applies R, t to points: x' = R x + t. R [...,3,3], t [...,3], points [...,N,3] -> [...,N,3].
torch::Tensor transform_points(const torch::Tensor& R, const torch::Tensor& t, const torch::Tensor& points);

}  // namespace hoi::geometry

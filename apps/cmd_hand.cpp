// `hoigpt hand …`: the hand model's facts (info) and pictures of named poses (show).
#include <torch/torch.h>
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>

#include <filesystem>
#include <iomanip>
#include <iostream>

#include "apps/cli.h"
#include "hoi/core/error.h"
#include "hoi/geometry/rotation.h"
#include "hoi/hand/hand_model.h"
#include "hoi/hand/mano_convert.h"
#include "hoi/hand/poses.h"
#include "hoi/render/glb_writer.h"
#include "hoi/render/mesh_sequence.h"
#include "hoi/render/panel_grid.h"
#include "hoi/render/png.h"

namespace hoi::cli {
namespace {

struct HandArgs {
  std::string side = "both";   // left | right | both
  std::string kind = "webxr";  // webxr | mano
  std::string model;           // file for --kind mano (or another glb for webxr)
  bool json = false;
  std::string pose = "all";
  std::string png, glb;
};

std::vector<hand::Side> sides_of(const std::string& s) {
  if (s == "both") return {hand::Side::kLeft, hand::Side::kRight};
  return {hand::parse_side(s)};
}

nlohmann::json hand_facts(const hand::HandModel& m) {
  auto kp = m.rest_keypoints();  // [21, 3]
  float wrist_to_middle_tip = (kp[hand::kMiddleTip] - kp[hand::kWrist]).norm().item<float>();
  auto lo = std::get<0>(m.template_vertices().min(0)), hi = std::get<0>(m.template_vertices().max(0));
  std::vector<float> extent(3);
  for (int i = 0; i < 3; ++i) extent[i] = (hi[i] - lo[i]).item<float>();
  std::vector<std::string> names(hand::keypoint_names().begin(), hand::keypoint_names().end());
  std::vector<int> parents(m.parents().begin(), m.parents().end());
  return {{"side", hand::side_name(m.side())},
          {"kind", m.kind()},
          {"source", m.source()},
          {"joints", hand::kNumJoints},
          {"keypoints", hand::kNumKeypoints},
          {"vertices", m.num_vertices()},
          {"faces", m.num_faces()},
          {"betas", m.num_betas()},
          {"parents", parents},
          {"keypoint_names", names},
          {"rest_extent_m", extent},
          {"wrist_to_middle_tip_m", wrist_to_middle_tip}};
}

int run_info(const HandArgs& a) {
  nlohmann::json all = nlohmann::json::array();
  for (auto side : sides_of(a.side)) all.push_back(hand_facts(*hand::load_hand_model(a.kind, side, a.model)));
  if (a.json) {
    std::cout << all.dump(2) << "\n";
    return 0;
  }
  for (const auto& h : all) {
    std::cout << h["side"].get<std::string>() << " hand (" << h["kind"].get<std::string>() << ", "
              << h["source"].get<std::string>() << ")\n"
              << "  joints " << h["joints"] << " (MANO order), keypoints " << h["keypoints"] << ", mesh "
              << h["vertices"] << " vertices / " << h["faces"] << " faces\n"
              << std::fixed << std::setprecision(3) << "  rest extent " << h["rest_extent_m"][0].get<float>() << " x "
              << h["rest_extent_m"][1].get<float>() << " x " << h["rest_extent_m"][2].get<float>()
              << " m, wrist to middle fingertip " << h["wrist_to_middle_tip_m"].get<float>() << " m\n";
  }
  return 0;
}

std::vector<geometry::Vec3f> to_vertices(const torch::Tensor& v) {  // [V, 3]
  auto c = v.detach().to(torch::kCPU, torch::kFloat32).contiguous();
  const float* p = c.data_ptr<float>();
  std::vector<geometry::Vec3f> out(c.size(0));
  for (int64_t i = 0; i < c.size(0); ++i) out[i] = {p[3 * i], p[3 * i + 1], p[3 * i + 2]};
  return out;
}

int run_show(const HandArgs& a) {
  if (a.png.empty() && a.glb.empty()) throw Error("hand show: give --png FILE and/or --glb FILE");
  std::vector<std::string> poses = a.pose == "all" ? hand::pose_names() : std::vector<std::string>{a.pose};
  const auto sides = sides_of(a.side);
  render::MeshSequence seq;
  seq.fps = 1.0f;
  std::vector<render::Panel> panels;
  for (auto side : sides) {
    auto model = hand::load_hand_model(a.kind, side, a.model);
    render::HandTrack track;
    track.name = hand::side_name(side) + "_hand";
    track.color = side == hand::Side::kLeft ? render::colors::left_hand : render::colors::right_hand;
    auto faces = model->faces().to(torch::kInt32).contiguous();
    const int32_t* f = faces.data_ptr<int32_t>();
    for (int64_t i = 0; i < faces.size(0); ++i) track.faces.push_back({f[3 * i], f[3 * i + 1], f[3 * i + 2]});
    // Canonical frame: palm -y, thumb +z, fingers -x (right) / +x (left). Shown palm down
    // (world -z), fingers forward (+y), left hand on the left, thumbs facing each other.
    const float m = side == hand::Side::kLeft ? 1.0f : -1.0f;
    auto R = torch::tensor({0.0f, 0.0f, m, m, 0.0f, 0.0f, 0.0f, 1.0f, 0.0f}).view({3, 3});
    auto angles = torch::stack([&] {
      std::vector<torch::Tensor> v;
      for (const auto& p : poses) v.push_back(hand::pose_angles(p));
      return v;
    }());  // [P, 16, 3]
    angles.select(1, 0).copy_(geometry::matrix_to_axis_angle(R).expand({(int64_t)poses.size(), 3}));
    auto trans = torch::zeros({(int64_t)poses.size(), 3});
    if (sides.size() == 2) trans.select(1, 0).fill_(side == hand::Side::kLeft ? -0.1f : 0.1f);
    auto out = model->forward_angles(angles, trans);
    for (size_t p = 0; p < poses.size(); ++p) track.frames.push_back(to_vertices(out.vertices[p]));
    seq.hands.push_back(std::move(track));
  }
  for (size_t p = 0; p < poses.size(); ++p) panels.push_back({render::frame_scene(seq, static_cast<int>(p)), poses[p]});
  if (!a.png.empty()) {
    render::PanelGridOptions opt;
    opt.tile.title = "hoigpt hand poses (" + a.kind + ")";
    opt.render.width = 420;
    opt.render.height = 300;
    opt.view.azimuth_deg = 60.0f;
    opt.view.elevation_deg = 30.0f;
    opt.tile.columns = 3;
    render::write_png(a.png, render::render_panels(panels, opt));
    std::cout << "wrote " << a.png << "\n";
  }
  if (!a.glb.empty()) {
    render::write_glb(a.glb, seq);
    std::cout << "wrote " << a.glb << " (" << poses.size() << " poses, one per second)\n";
  }
  return 0;
}

Register reg([](CLI::App& app, GlobalOptions& g) {
  auto* hand = app.add_subcommand("hand", "the hand model: MANO-compatible 16-joint pose, 21 keypoints");
  hand->require_subcommand(1);
  auto a = std::make_shared<HandArgs>();
  auto add_model = [a](CLI::App* c) {
    c->add_option("--side", a->side, "left, right or both")->capture_default_str();
    c->add_option("--kind", a->kind, "hand model: webxr (WebXR generic hand) or mano")->capture_default_str();
    c->add_option("--model", a->model, "model file (mano: converted .safetensors; webxr: a .glb)");
  };
  auto* info = hand->add_subcommand("info", "joints, keypoints and mesh size of the hand model");
  add_model(info);
  info->add_flag("--json", a->json, "print JSON");
  info->callback([a, &g] { g.action = [a] { return run_info(*a); }; });

  auto* show = hand->add_subcommand("show", "render the hand in named poses");
  add_model(show);
  show->add_option("--pose", a->pose, "rest, fist, pinch, power, precision, lateral, or all")->capture_default_str();
  show->add_option("--png", a->png, "write a picture");
  show->add_option("--glb", a->glb, "write an animated glTF (one pose per second)");
  show->callback([a, &g] { g.action = [a] { return run_show(*a); }; });

  auto cm = std::make_shared<std::pair<std::string, std::string>>();
  auto* convert = hand->add_subcommand(
      "convert-mano", "MANO's MANO_RIGHT.pkl / MANO_LEFT.pkl -> the .safetensors arrays --kind mano and --mano read");
  convert->add_option("--in", cm->first, "a MANO .pkl, or the folder holding MANO_RIGHT.pkl and MANO_LEFT.pkl")
      ->required();
  convert->add_option("--out", cm->second, "folder for MANO_RIGHT.safetensors / MANO_LEFT.safetensors")->required();
  convert->callback([cm, &g] {
    g.action = [cm] {
      std::vector<std::string> inputs;
      if (std::filesystem::is_directory(cm->first)) {
        for (const char* f : {"MANO_RIGHT.pkl", "MANO_LEFT.pkl"}) {
          const auto p = std::filesystem::path(cm->first) / f;
          check(std::filesystem::exists(p), "hand convert-mano: '" + p.string() +
                                                "' is missing; give the MANO download's models/ folder or one .pkl");
          inputs.push_back(p.string());
        }
      } else {
        inputs.push_back(cm->first);
      }
      for (const auto& in : inputs) {
        const auto r = hand::convert_mano_pickle(in, cm->second);
        std::cout << "wrote " << r.path << " (" << r.side << " hand, from " << in << ")\n";
      }
      return 0;
    };
  });
});

}  // namespace
}  // namespace hoi::cli

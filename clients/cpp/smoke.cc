// Cross-language smoke client: drives a running viswarp-server from C++ through the
// stubs protoc + grpc_cpp_plugin generate from proto/ (the code an Unreal plugin
// would compile).
//
// Enters: argv[1] = HOST:PORT of a running server.
// Leaves: one line per check on stdout; exit 0 when every check passed, else exit 1
// with a `FAIL: ...` line naming the check and the values seen.
//
// Checks: EstimateFeatures on the built-in `pillar` scene and a 30-frame WarpSession
// stream (frame k+1 written after result k was read) warping the right arm so the
// waving right hand shows from behind the pillar.
#include <grpcpp/grpcpp.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <sstream>
#include <stdexcept>
#include <string>
#include <vector>

#include "viswarp/v1/perception.grpc.pb.h"
#include "viswarp/v1/warp.grpc.pb.h"

namespace v1 = viswarp::v1;

namespace {

constexpr int kFrames = 30;
constexpr double kFps = 30.0;

struct CheckFailed : std::runtime_error {
  using std::runtime_error::runtime_error;
};

void Check(bool cond, const std::string& msg) {
  if (!cond) throw CheckFailed(msg);
}

std::string RpcError(const char* what, const grpc::Status& s) {
  std::ostringstream o;
  o << what << " failed: code " << s.error_code() << ": " << s.error_message();
  return o.str();
}

std::chrono::system_clock::time_point Deadline(int seconds) {
  return std::chrono::system_clock::now() + std::chrono::seconds(seconds);
}

// The e2e tests' view: 3.2 m in front, the pillar between camera and right hand.
void SetCamera(v1::Camera* c) {
  c->mutable_position()->set_x(0.0f);
  c->mutable_position()->set_y(1.5f);
  c->mutable_position()->set_z(3.2f);
  c->mutable_look_at()->mutable_target()->set_y(1.25f);
  c->set_fov_y_deg(50.0f);
  c->set_width_px(128);
  c->set_height_px(128);
}

// At 0.5 s into the wave the pillar hides more than half of the right hand; the
// stream holds that pose so only the warp moves it.
void SetPose(v1::Pose* p) {
  p->mutable_clip()->set_clip("wave_right");
  p->mutable_clip()->set_time_s(0.5f);
  p->mutable_clip()->set_loop(true);
}

void CheckEstimate(const std::shared_ptr<grpc::Channel>& ch) {
  auto stub = v1::PerceptionService::NewStub(ch);
  v1::EstimateFeaturesRequest req;
  req.set_scene_id("pillar");
  SetPose(req.mutable_pose());
  SetCamera(req.mutable_camera());
  for (auto kind : {v1::FEATURE_KIND_COVERAGE, v1::FEATURE_KIND_VISIBILITY}) {
    auto* f = req.add_features();
    f->set_kind(kind);
    f->add_parts("hand_r");
  }
  v1::EstimateFeaturesResponse res;
  grpc::ClientContext ctx;
  ctx.set_deadline(Deadline(60));
  grpc::Status s = stub->EstimateFeatures(&ctx, req, &res);
  Check(s.ok(), RpcError("EstimateFeatures", s));
  Check(res.values_size() == 2, "EstimateFeatures returned " + std::to_string(res.values_size()) + " values, want 2");
  const auto& cov = res.values(0);
  const auto& vis = res.values(1);
  Check(cov.value() > 0 && cov.perceived_pixels() > 0,
        "hand_r coverage behind the pillar " + std::to_string(cov.value()) + ", want > 0");
  Check(vis.value() >= 0 && vis.value() <= 1, "hand_r visibility " + std::to_string(vis.value()) + " outside [0, 1]");
  std::printf("EstimateFeatures pillar: hand_r coverage %.5f (%llu px), visibility %.4f (%llu/%llu px)\n", cov.value(),
              static_cast<unsigned long long>(cov.perceived_pixels()), vis.value(),
              static_cast<unsigned long long>(vis.perceived_pixels()),
              static_cast<unsigned long long>(vis.unoccluded_pixels()));
}

void CheckWarpSession(const std::shared_ptr<grpc::Channel>& ch) {
  auto stub = v1::WarpService::NewStub(ch);
  grpc::ClientContext ctx;
  ctx.set_deadline(Deadline(240));
  auto stream = stub->WarpSession(&ctx);

  v1::WarpSessionRequest cfg;
  auto* c = cfg.mutable_config();
  c->set_scene_id("pillar");
  for (auto u : {v1::STANDARD_UNIT_RIGHT_SHOULDER_FLEXION, v1::STANDARD_UNIT_RIGHT_SHOULDER_ABDUCTION,
                 v1::STANDARD_UNIT_RIGHT_SHOULDER_ROTATION, v1::STANDARD_UNIT_RIGHT_ELBOW_FLEXION,
                 v1::STANDARD_UNIT_RIGHT_ELBOW_TWIST}) {
    c->add_units()->set_standard(u);
  }
  auto* t = c->add_targets();
  t->mutable_feature()->set_kind(v1::FEATURE_KIND_COVERAGE);
  for (const char* p : {"hand_r", "head", "torso"}) t->mutable_feature()->add_parts(p);
  t->set_direction(v1::TARGET_DIRECTION_MAXIMIZE);
  t->set_weight(1.0);
  c->mutable_controller()->set_ds_max(0.005);
  c->mutable_controller()->set_max_step_rad(0.15);
  c->mutable_controller()->set_h_rad(0.05);
  c->set_report_unwarped(true);
  Check(stream->Write(cfg), "WarpSession: writing the config failed");

  v1::WarpSessionResponse msg;
  Check(stream->Read(&msg), "WarpSession: no reply to the config");
  Check(msg.has_started(), "WarpSession: first reply is not `started`");
  const auto started = msg.started();
  Check(started.units_size() == 5, "WarpSession: " + std::to_string(started.units_size()) + " units resolved, want 5");

  std::vector<double> values;
  std::vector<double> last_omega;
  for (int k = 0; k < kFrames; ++k) {
    v1::WarpSessionRequest req;
    auto* f = req.mutable_frame();
    f->set_frame_index(k);
    SetPose(f->mutable_pose());
    SetCamera(f->mutable_camera());
    f->set_dt_s(static_cast<float>(1.0 / kFps));
    Check(stream->Write(req), "WarpSession: writing frame " + std::to_string(k) + " failed");
    Check(stream->Read(&msg), "WarpSession: no result for frame " + std::to_string(k));
    Check(msg.has_result(), "WarpSession: reply " + std::to_string(k) + " is not a result");
    const auto& r = msg.result();
    Check(r.frame_index() == static_cast<uint64_t>(k), "result " + std::to_string(k) + " echoes another frame_index");
    Check(r.omega_size() == 5, "frame " + std::to_string(k) + ": " + std::to_string(r.omega_size()) + " omegas");
    for (int i = 0; i < r.omega_size(); ++i) {
      const double w = r.omega(i);
      Check(std::isfinite(w), "frame " + std::to_string(k) + ": omega not finite");
      Check(w >= started.units(i).min_rad() - 1e-6 && w <= started.units(i).max_rad() + 1e-6,
            "frame " + std::to_string(k) + ": " + started.units(i).name() + " outside its limits");
    }
    Check(r.features_size() == 1, "frame " + std::to_string(k) + ": features missing");
    values.push_back(r.features(0).value());
    last_omega.assign(r.omega().begin(), r.omega().end());
  }
  Check(stream->WritesDone(), "WarpSession: half-close failed");
  Check(!stream->Read(&msg), "WarpSession: a reply after the last frame");
  grpc::Status s = stream->Finish();
  Check(s.ok(), RpcError("WarpSession", s));

  const double first = values.front();
  const double last_min = *std::min_element(values.end() - 5, values.end());
  Check(last_min > first, "WarpSession: " + started.target_names(0) + " last 5 frames (min " +
                              std::to_string(last_min) + ") not above frame 0's " + std::to_string(first));
  std::printf("WarpSession pillar: %d frames; %s frame 0 %.5f, frame %d %.5f; final omega [", kFrames,
              started.target_names(0).c_str(), first, kFrames - 1, values.back());
  for (size_t i = 0; i < last_omega.size(); ++i) std::printf("%s%+.3f", i ? ", " : "", last_omega[i]);
  std::printf("] rad\n");
}

}  // namespace

int main(int argc, char** argv) {
  if (argc != 2) {
    std::fprintf(stderr, "usage: %s HOST:PORT\n", argv[0]);
    return 2;
  }
  auto ch = grpc::CreateChannel(argv[1], grpc::InsecureChannelCredentials());
  try {
    Check(ch->WaitForConnected(Deadline(60)), std::string("no connection to ") + argv[1] + " within 60 s");
    CheckEstimate(ch);
    CheckWarpSession(ch);
  } catch (const CheckFailed& e) {
    std::fprintf(stderr, "FAIL: c++ client: %s\n", e.what());
    return 1;
  }
  std::printf("c++ client: all checks passed\n");
  return 0;
}

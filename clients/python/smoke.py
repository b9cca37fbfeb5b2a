"""Cross-language smoke client: drives a running viswarp-server from Python.

Enters: `--addr HOST:PORT` of a running server; the stubs generated from proto/
by grpcio-tools must be importable (PYTHONPATH, see .ci/clients.sh).
Leaves: one line per check on stdout; exit 0 when every check passed, else exit 1
with a `FAIL: ...` line naming the check and the values seen.

Checks: health Check (overall and per service), reflection lists the four
viswarp.v1 services, EstimateFeatures on the built-in `pillar` scene, and a
30-frame WarpSession stream warping the right arm so the waving right hand shows
from behind the pillar.
"""

import argparse
import math
import sys
import time

import grpc
from grpc_health.v1 import health_pb2, health_pb2_grpc
from grpc_reflection.v1alpha.proto_reflection_descriptor_database import (
    ProtoReflectionDescriptorDatabase,
)

from viswarp.v1 import common_pb2 as common
from viswarp.v1 import perception_pb2 as perception
from viswarp.v1 import perception_pb2_grpc
from viswarp.v1 import warp_pb2 as warp
from viswarp.v1 import warp_pb2_grpc

SERVICES = [
    "viswarp.v1.AssetService",
    "viswarp.v1.SceneService",
    "viswarp.v1.PerceptionService",
    "viswarp.v1.WarpService",
]
FRAMES = 30
FPS = 30.0
# At 0.5 s into the wave the pillar hides more than half of the right hand
# (visibility ~0.43 at 128 x 128); the stream holds that pose so only the warp moves it.
CLIP, CLIP_TIME_S = "wave_right", 0.5
CONTROLLED_PARTS = ["hand_r", "head", "torso"]
RIGHT_ARM_UNITS = [
    warp.STANDARD_UNIT_RIGHT_SHOULDER_FLEXION,
    warp.STANDARD_UNIT_RIGHT_SHOULDER_ABDUCTION,
    warp.STANDARD_UNIT_RIGHT_SHOULDER_ROTATION,
    warp.STANDARD_UNIT_RIGHT_ELBOW_FLEXION,
    warp.STANDARD_UNIT_RIGHT_ELBOW_TWIST,
]
DEADLINE_S = 60.0


class CheckFailed(Exception):
    pass


def check(cond, msg):
    if not cond:
        raise CheckFailed(msg)


def camera():
    """The e2e tests' view: 3.2 m in front, the pillar between camera and right hand."""
    return common.Camera(
        position=common.Vec3(x=0.0, y=1.5, z=3.2),
        look_at=common.LookAt(target=common.Vec3(x=0.0, y=1.25, z=0.0)),
        fov_y_deg=50.0,
        width_px=128,
        height_px=128,
    )


def check_health(channel):
    stub = health_pb2_grpc.HealthStub(channel)
    for service in [""] + SERVICES:
        r = stub.Check(health_pb2.HealthCheckRequest(service=service), timeout=DEADLINE_S)
        check(
            r.status == health_pb2.HealthCheckResponse.SERVING,
            f"health of {service or '<server>'!r}: {health_pb2.HealthCheckResponse.ServingStatus.Name(r.status)}",
        )
    print(f"health: SERVING for the server and {len(SERVICES)} services")


def check_reflection(channel):
    services = ProtoReflectionDescriptorDatabase(channel).get_services()
    missing = [s for s in SERVICES if s not in services]
    check(not missing, f"reflection lists {services}, missing {missing}")
    print(f"reflection: {len(services)} services: {', '.join(services)}")


def check_estimate(channel):
    stub = perception_pb2_grpc.PerceptionServiceStub(channel)
    r = stub.EstimateFeatures(
        perception.EstimateFeaturesRequest(
            scene_id="pillar",
            pose=common.Pose(clip=common.ClipTime(clip=CLIP, time_s=CLIP_TIME_S, loop=True)),
            camera=camera(),
            features=[
                common.FeatureSpec(kind=common.FEATURE_KIND_COVERAGE, parts=["hand_r"]),
                common.FeatureSpec(kind=common.FEATURE_KIND_VISIBILITY, parts=["hand_r"]),
            ],
        ),
        timeout=DEADLINE_S,
    )
    check(len(r.values) == 2, f"EstimateFeatures returned {len(r.values)} values, want 2")
    cov, vis = r.values
    check(cov.name == "coverage:hand_r", f"default feature name {cov.name!r}")
    check(cov.value > 0 and cov.perceived_pixels > 0, f"hand_r coverage behind the pillar {cov.value} ({cov.perceived_pixels} px), want > 0")
    check(0.0 <= vis.value <= 1.0, f"hand_r visibility {vis.value} outside [0, 1]")
    check(vis.unoccluded_pixels >= vis.perceived_pixels, f"visibility pixels {vis.perceived_pixels} > unoccluded {vis.unoccluded_pixels}")
    print(
        f"EstimateFeatures pillar: hand_r coverage {cov.value:.5f} ({cov.perceived_pixels} px), "
        f"visibility {vis.value:.4f} ({vis.perceived_pixels}/{vis.unoccluded_pixels} px), "
        f"{r.primary_rays} primary rays, {r.timings.total_ms:.1f} ms"
    )


def warp_requests():
    yield warp.WarpSessionRequest(
        config=warp.WarpConfig(
            scene_id="pillar",
            units=[warp.WarpUnitSpec(standard=u) for u in RIGHT_ARM_UNITS],
            targets=[
                warp.FeatureTarget(
                    feature=common.FeatureSpec(kind=common.FEATURE_KIND_COVERAGE, parts=CONTROLLED_PARTS),
                    direction=warp.TARGET_DIRECTION_MAXIMIZE,
                    weight=1.0,
                )
            ],
            controller=warp.ControllerParams(ds_max=0.005, max_step_rad=0.15, h_rad=0.05),
            report_unwarped=True,
        )
    )
    for k in range(FRAMES):
        yield warp.WarpSessionRequest(
            frame=warp.WarpFrame(
                frame_index=k,
                pose=common.Pose(clip=common.ClipTime(clip=CLIP, time_s=CLIP_TIME_S, loop=True)),
                camera=camera(),
                dt_s=1.0 / FPS,
            )
        )


def check_warp_session(channel):
    stub = warp_pb2_grpc.WarpServiceStub(channel)
    t0 = time.monotonic()
    replies = list(stub.WarpSession(warp_requests(), timeout=DEADLINE_S * 4))
    elapsed = time.monotonic() - t0
    check(len(replies) == FRAMES + 1, f"WarpSession sent {len(replies)} messages, want 1 started + {FRAMES} results")
    check(replies[0].WhichOneof("msg") == "started", f"first reply is {replies[0].WhichOneof('msg')}, want started")
    started = replies[0].started
    check(len(started.units) == len(RIGHT_ARM_UNITS), f"{len(started.units)} units resolved, want {len(RIGHT_ARM_UNITS)}")
    check(all(u.name.startswith("right_") for u in started.units), f"units {[u.name for u in started.units]}")
    results = [r.result for r in replies[1:]]
    check(all(r.WhichOneof("msg") == "result" for r in replies[1:]), "a later reply is not a result")
    check(len(results) == FRAMES, f"{len(results)} results, want {FRAMES}")
    for k, r in enumerate(results):
        check(r.frame_index == k, f"result {k} echoes frame_index {r.frame_index}")
        check(len(r.omega) == len(RIGHT_ARM_UNITS), f"frame {k}: {len(r.omega)} omegas")
        check(all(math.isfinite(w) for w in r.omega), f"frame {k}: omega not finite: {list(r.omega)}")
        for w, u in zip(r.omega, started.units):
            check(u.min_rad - 1e-6 <= w <= u.max_rad + 1e-6, f"frame {k}: {u.name} = {w} outside [{u.min_rad}, {u.max_rad}]")
        check(len(r.features) == 1 and 0.0 <= r.features[0].value <= 1.0, f"frame {k}: features {list(r.features)}")
    first = results[0].features[0].value
    last = [r.features[0].value for r in results[-5:]]
    last_unwarped = [r.unwarped_features[0].value for r in results[-5:]]
    name = started.target_names[0]
    check(
        min(last) > first,
        f"{name}: last 5 frames {[round(v, 5) for v in last]} not all above frame 0's {first:.5f}",
    )
    check(
        all(w > u for w, u in zip(last, last_unwarped)),
        f"{name}: warped {[round(v, 5) for v in last]} not above unwarped {[round(v, 5) for v in last_unwarped]}",
    )
    print(
        f"WarpSession pillar: {len(results)} frames in {elapsed:.2f} s; {name} frame 0 {first:.5f} "
        f"({results[0].features[0].perceived_pixels} px, unwarped {results[0].unwarped_features[0].value:.5f}), "
        f"frame {FRAMES - 1} {results[-1].features[0].perceived_pixels} px, "
        f"last 5 {' '.join(f'{v:.5f}' for v in last)} (unwarped {' '.join(f'{v:.5f}' for v in last_unwarped)}); "
        f"final omega [{', '.join(f'{w:+.3f}' for w in results[-1].omega)}] rad"
    )


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--addr", required=True, help="HOST:PORT of a running viswarp-server")
    args = ap.parse_args()
    with grpc.insecure_channel(args.addr) as channel:
        try:
            grpc.channel_ready_future(channel).result(timeout=DEADLINE_S)
            for step in (check_health, check_reflection, check_estimate, check_warp_session):
                step(channel)
        except CheckFailed as e:
            print(f"FAIL: python client: {e}", file=sys.stderr)
            return 1
        except grpc.RpcError as e:
            print(f"FAIL: python client: RPC failed: {e.code().name}: {e.details()}", file=sys.stderr)
            return 1
        except grpc.FutureTimeoutError:
            print(f"FAIL: python client: no connection to {args.addr} within {DEADLINE_S} s", file=sys.stderr)
            return 1
    print("python client: all checks passed")
    return 0


if __name__ == "__main__":
    sys.exit(main())

#!/usr/bin/env node
// Cross-language smoke client: drives a running viswarp-server from Node.
//
// Enters: `--addr HOST:PORT` of a running server; the .proto files are loaded at
// run time from ../../proto with @grpc/proto-loader (no generated code).
// Leaves: one line per check on stdout; exit 0 when every check passed, else exit 1
// with a `FAIL: ...` line naming the check and the values seen.
//
// Checks: grpc.health.v1 Check (overall and per service), reflection v1 lists the
// four viswarp.v1 services and WarpService's methods, EstimateFeatures on the
// built-in `pillar` scene, and a 30-frame WarpSession stream (each frame written
// once the previous result arrived) warping the right arm so the waving right hand
// shows from behind the pillar.
'use strict';

const path = require('node:path');
const fs = require('node:fs');
const grpc = require('@grpc/grpc-js');
const protoLoader = require('@grpc/proto-loader');
const health = require('grpc-health-check');
const { GrpcReflection } = require('grpc-js-reflection-client');

const PROTO_ROOT = path.resolve(__dirname, '..', '..', 'proto');
const SERVICES = [
  'viswarp.v1.AssetService',
  'viswarp.v1.SceneService',
  'viswarp.v1.PerceptionService',
  'viswarp.v1.WarpService',
];
const FRAMES = 30;
const FPS = 30;
// At 0.5 s into the wave the pillar hides more than half of the right hand
// (visibility ~0.43 at 128 x 128); the stream holds that pose so only the warp moves it.
const POSE = { clip: { clip: 'wave_right', time_s: 0.5, loop: true } };
const CONTROLLED_PARTS = ['hand_r', 'head', 'torso'];
const RIGHT_ARM_UNITS = [
  'STANDARD_UNIT_RIGHT_SHOULDER_FLEXION',
  'STANDARD_UNIT_RIGHT_SHOULDER_ABDUCTION',
  'STANDARD_UNIT_RIGHT_SHOULDER_ROTATION',
  'STANDARD_UNIT_RIGHT_ELBOW_FLEXION',
  'STANDARD_UNIT_RIGHT_ELBOW_TWIST',
];
const DEADLINE_MS = 60_000;

class CheckFailed extends Error {}

function check(cond, msg) {
  if (!cond) throw new CheckFailed(msg);
}

const deadline = (ms = DEADLINE_MS) => ({ deadline: Date.now() + ms });

// Promisified unary call.
const unary = (client, method, req) =>
  new Promise((resolve, reject) =>
    client[method](req, deadline(), (err, res) => (err ? reject(err) : resolve(res))),
  );

// The e2e tests' view: 3.2 m in front, the pillar between camera and right hand.
const CAMERA = {
  position: { x: 0, y: 1.5, z: 3.2 },
  look_at: { target: { x: 0, y: 1.25, z: 0 } },
  fov_y_deg: 50,
  width_px: 128,
  height_px: 128,
};

function loadViswarp() {
  const files = fs
    .readdirSync(path.join(PROTO_ROOT, 'viswarp', 'v1'))
    .filter((f) => f.endsWith('.proto'))
    .map((f) => `viswarp/v1/${f}`);
  const def = protoLoader.loadSync(files, {
    includeDirs: [PROTO_ROOT],
    keepCase: true,
    longs: Number,
    enums: String,
    defaults: true,
    oneofs: true,
  });
  return grpc.loadPackageDefinition(def).viswarp.v1;
}

async function checkHealth(addr, creds) {
  const Health = grpc.makeGenericClientConstructor(health.service, 'Health');
  const client = new Health(addr, creds);
  try {
    for (const service of ['', ...SERVICES]) {
      const r = await unary(client, 'check', { service });
      check(r.status === 'SERVING', `health of '${service || '<server>'}': ${r.status}`);
    }
  } finally {
    client.close();
  }
  console.log(`health: SERVING for the server and ${SERVICES.length} services`);
}

async function checkReflection(addr, creds) {
  const reflection = new GrpcReflection(addr, creds, {}, 'v1');
  const services = await reflection.listServices('*', deadline());
  const missing = SERVICES.filter((s) => !services.includes(s));
  check(missing.length === 0, `reflection lists ${services}, missing ${missing}`);
  const methods = (await reflection.listMethods('viswarp.v1.WarpService', deadline())).map((m) => m.name);
  for (const m of ['WarpSession', 'WarpStep', 'WarpClip']) {
    check(methods.includes(m), `reflected WarpService methods ${methods} lack ${m}`);
  }
  console.log(`reflection (v1): ${services.length} services: ${services.join(', ')}; WarpService: ${methods.join(', ')}`);
}

async function checkEstimate(pkg, addr, creds) {
  const client = new pkg.PerceptionService(addr, creds);
  try {
    const r = await unary(client, 'EstimateFeatures', {
      scene_id: 'pillar',
      pose: POSE,
      camera: CAMERA,
      features: [
        { kind: 'FEATURE_KIND_COVERAGE', parts: ['hand_r'] },
        { kind: 'FEATURE_KIND_VISIBILITY', parts: ['hand_r'] },
      ],
    });
    check(r.values.length === 2, `EstimateFeatures returned ${r.values.length} values, want 2`);
    const [cov, vis] = r.values;
    check(cov.name === 'coverage:hand_r', `default feature name '${cov.name}'`);
    check(cov.value > 0 && cov.perceived_pixels > 0, `hand_r coverage behind the pillar ${cov.value} (${cov.perceived_pixels} px), want > 0`);
    check(vis.value >= 0 && vis.value <= 1, `hand_r visibility ${vis.value} outside [0, 1]`);
    check(vis.unoccluded_pixels >= vis.perceived_pixels, `visibility pixels ${vis.perceived_pixels} > unoccluded ${vis.unoccluded_pixels}`);
    console.log(
      `EstimateFeatures pillar: hand_r coverage ${cov.value.toFixed(5)} (${cov.perceived_pixels} px), ` +
        `visibility ${vis.value.toFixed(4)} (${vis.perceived_pixels}/${vis.unoccluded_pixels} px), ` +
        `${r.primary_rays} primary rays, ${r.timings.total_ms.toFixed(1)} ms`,
    );
  } finally {
    client.close();
  }
}

// Runs the stream in lockstep: the config, then frame k+1 once result k arrived.
function warpStream(pkg, addr, creds) {
  const client = new pkg.WarpService(addr, creds);
  return new Promise((resolve, reject) => {
    const replies = [];
    const call = client.WarpSession(deadline(4 * DEADLINE_MS));
    const sendFrame = (k) =>
      call.write({ frame: { frame_index: k, pose: POSE, camera: CAMERA, dt_s: 1 / FPS } });
    call.on('data', (msg) => {
      replies.push(msg);
      const results = replies.length - 1;
      if (results < FRAMES) sendFrame(results);
      else call.end();
    });
    call.on('error', (err) => {
      client.close();
      reject(err);
    });
    call.on('end', () => {
      client.close();
      resolve(replies);
    });
    call.write({
      config: {
        scene_id: 'pillar',
        units: RIGHT_ARM_UNITS.map((standard) => ({ standard })),
        targets: [
          {
            feature: { kind: 'FEATURE_KIND_COVERAGE', parts: CONTROLLED_PARTS },
            direction: 'TARGET_DIRECTION_MAXIMIZE',
            weight: 1,
          },
        ],
        controller: { ds_max: 0.005, max_step_rad: 0.15, h_rad: 0.05 },
        report_unwarped: true,
      },
    });
  });
}

async function checkWarpSession(pkg, addr, creds) {
  const t0 = process.hrtime.bigint();
  const replies = await warpStream(pkg, addr, creds);
  const elapsed = Number(process.hrtime.bigint() - t0) / 1e9;
  check(replies.length === FRAMES + 1, `WarpSession sent ${replies.length} messages, want 1 started + ${FRAMES} results`);
  check(replies[0].msg === 'started', `first reply is ${replies[0].msg}, want started`);
  const started = replies[0].started;
  check(started.units.length === RIGHT_ARM_UNITS.length, `${started.units.length} units resolved, want ${RIGHT_ARM_UNITS.length}`);
  check(started.units.every((u) => u.name.startsWith('right_')), `units ${started.units.map((u) => u.name)}`);
  check(replies.slice(1).every((r) => r.msg === 'result'), 'a later reply is not a result');
  const results = replies.slice(1).map((r) => r.result);
  results.forEach((r, k) => {
    check(r.frame_index === k, `result ${k} echoes frame_index ${r.frame_index}`);
    check(r.omega.length === RIGHT_ARM_UNITS.length, `frame ${k}: ${r.omega.length} omegas`);
    check(r.omega.every(Number.isFinite), `frame ${k}: omega not finite: ${r.omega}`);
    r.omega.forEach((w, i) => {
      const u = started.units[i];
      check(w >= u.min_rad - 1e-6 && w <= u.max_rad + 1e-6, `frame ${k}: ${u.name} = ${w} outside [${u.min_rad}, ${u.max_rad}]`);
    });
    check(r.features.length === 1 && r.features[0].value >= 0 && r.features[0].value <= 1, `frame ${k}: features ${JSON.stringify(r.features)}`);
  });
  const name = started.target_names[0];
  const first = results[0].features[0].value;
  const last = results.slice(-5).map((r) => r.features[0].value);
  const lastUnwarped = results.slice(-5).map((r) => r.unwarped_features[0].value);
  const fmt = (vs) => vs.map((v) => v.toFixed(5)).join(' ');
  check(Math.min(...last) > first, `${name}: last 5 frames ${fmt(last)} not all above frame 0's ${first.toFixed(5)}`);
  check(last.every((w, i) => w > lastUnwarped[i]), `${name}: warped ${fmt(last)} not above unwarped ${fmt(lastUnwarped)}`);
  const omega = results[FRAMES - 1].omega.map((w) => (w >= 0 ? '+' : '') + w.toFixed(3)).join(', ');
  console.log(
    `WarpSession pillar: ${results.length} frames in ${elapsed.toFixed(2)} s; ${name} frame 0 ${first.toFixed(5)} ` +
      `(${results[0].features[0].perceived_pixels} px), frame ${FRAMES - 1} ${results[FRAMES - 1].features[0].perceived_pixels} px, ` +
      `last 5 ${fmt(last)} (unwarped ${fmt(lastUnwarped)}); final omega [${omega}] rad`,
  );
}

async function main() {
  const i = process.argv.indexOf('--addr');
  const addr = i > 0 ? process.argv[i + 1] : undefined;
  if (!addr) {
    console.error('usage: node smoke.js --addr HOST:PORT');
    return 2;
  }
  const creds = grpc.credentials.createInsecure();
  try {
    const pkg = loadViswarp();
    await checkHealth(addr, creds);
    await checkReflection(addr, creds);
    await checkEstimate(pkg, addr, creds);
    await checkWarpSession(pkg, addr, creds);
  } catch (e) {
    if (e instanceof CheckFailed) console.error(`FAIL: node client: ${e.message}`);
    else if (e && e.code !== undefined && e.details !== undefined)
      console.error(`FAIL: node client: RPC failed: ${grpc.status[e.code]}: ${e.details}`);
    else console.error(`FAIL: node client: ${e && e.stack ? e.stack : e}`);
    return 1;
  }
  console.log('node client: all checks passed');
  return 0;
}

main().then((code) => {
  process.exitCode = code;
});

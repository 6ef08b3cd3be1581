// Drives one robot through the station's Foxglove endpoint with Foxglove's own client
// library (@foxglove/ws-protocol from npm, the one the Foxglove app is built on), and
// checks what the station sends with a standard JSON Schema validator (Ajv).
//
// node foxglove_client.cjs WS_URL TOKEN ROBOT
//
// Prints one JSON line per finding on stdout, for the Rust test to read:
//   {"serverInfo": …}                       the server's hello
//   {"channel": …}                          each advertised channel
//   {"state": …, "timestamp_ns": "…"}       a state as decoded from Message Data
//   {"event": …, "topic": "…"}              a message on another channel (a foxglove.Log)
//   {"sent": {"linear_x": X}}               a Twist published on cmd_vel
//   {"done": true, …}                       the robot drove 5 mm forward, then stopped
//   {"service": …}                          the /fleet/stop service as advertised
//   {"serviceResponse": …, "callId": N}     what calling it answered (std_srvs Trigger)
//   {"parameterValues": {parameters, id}}   every parameter, asked once states flow
// and exits 0; on any protocol error, schema violation or timeout it prints
// {"error": "…"} and exits 1.

"use strict";
const { FoxgloveClient } = require("@foxglove/ws-protocol");
const WebSocket = require("ws");
const Ajv2020 = require("ajv/dist/2020").default;

const [url, token, robot] = process.argv.slice(2);
const say = (finding) => process.stdout.write(JSON.stringify(finding) + "\n");
const fail = (error) => {
  say({ error: String(error) });
  process.exit(1);
};
setTimeout(() => fail("timed out after 30 s"), 30_000).unref();

const ws = new WebSocket(`${url}?access_token=${encodeURIComponent(token)}`, [
  FoxgloveClient.SUPPORTED_SUBPROTOCOL,
]);
const client = new FoxgloveClient({ ws });
const ajv = new Ajv2020({ strict: false, allErrors: true });
// The numeric formats the station's schemas name (schemars'): checked, not ignored.
for (const unsigned of ["uint8", "uint16", "uint32", "uint64"]) {
  ajv.addFormat(unsigned, { type: "number", validate: (x) => Number.isInteger(x) && x >= 0 });
}
for (const real of ["float", "double"]) {
  ajv.addFormat(real, { type: "number", validate: Number.isFinite });
}
const decoder = new TextDecoder();
const stateTopic = `/robots/${robot}/state`;
let stateSubscription = null;
let twistChannel = null;
let twistTimer = null;
// forward → stopping → done
let phase = "forward";
let states = 0;
let fleetStop = null;
let odometryAtStart = null;

client.on("error", fail);
client.on("close", (event) => {
  if (phase !== "done") fail(`closed: ${event.code} ${event.reason}`);
});
let capabilities = [];
client.on("serverInfo", (info) => {
  say({ serverInfo: info });
  capabilities = info.capabilities;
  if (!info.capabilities.includes("clientPublish")) fail("no clientPublish capability");
  twistChannel = client.advertise({
    topic: `/robots/${robot}/cmd_vel`,
    encoding: "json",
    schemaName: "geometry_msgs/Twist",
  });
});
client.on("advertiseServices", (services) => {
  for (const service of services) {
    say({ service });
    if (service.name === "/fleet/stop") fleetStop = service;
  }
});
client.on("parameterValues", ({ parameters, id }) => say({ parameterValues: { parameters, id } }));
client.on("serviceCallFailure", (failure) => fail(`service call failed: ${failure.message}`));
client.on("serviceCallResponse", ({ serviceId, callId, encoding, data }) => {
  if (serviceId !== fleetStop.id || encoding !== "json") fail(`response ${serviceId} in ${encoding}`);
  say({ serviceResponse: JSON.parse(decoder.decode(data)), callId });
  phase = "done";
  client.close();
  process.exit(0);
});
client.on("status", (status) => {
  // Level 2 is an error: a refused advertisement or message.
  if (status.level >= 2) fail(`status: ${status.message}`);
});
// Every advertised channel: its schema compiled, and subscribed to, the state last (so
// that its subscription id is not 0, whose bytes read the same in either byte order).
const subscriptions = new Map();
client.on("advertise", (channels) => {
  const ordered = [...channels].sort((a, b) => (a.topic === stateTopic) - (b.topic === stateTopic));
  for (const channel of ordered) {
    say({ channel });
    if (channel.encoding !== "json" || channel.schemaEncoding !== "jsonschema") {
      fail(`${channel.topic}: encoding ${channel.encoding}, schema ${channel.schemaEncoding}`);
    }
    let validate;
    try {
      validate = ajv.compile(JSON.parse(channel.schema));
    } catch (e) {
      fail(`${channel.topic}: its schema does not compile: ${e}`);
    }
    const id = client.subscribe(channel.id);
    subscriptions.set(id, { topic: channel.topic, validate });
    if (channel.topic === stateTopic) stateSubscription = id;
  }
});

function publishTwist(linearX) {
  const twist = { linear: { x: linearX, y: 0, z: 0 }, angular: { x: 0, y: 0, z: 0 } };
  client.sendMessage(twistChannel, new TextEncoder().encode(JSON.stringify(twist)));
}

client.on("message", ({ subscriptionId, timestamp, data }) => {
  const subscription = subscriptions.get(subscriptionId);
  if (subscription === undefined) fail(`Message Data for subscription ${subscriptionId}`);
  const message = JSON.parse(decoder.decode(data));
  if (!subscription.validate(message)) {
    fail(`${subscription.topic}: a message does not fit its schema: ${ajv.errorsText(subscription.validate.errors)}`);
  }
  if (subscriptionId !== stateSubscription) {
    say({ event: message, topic: subscription.topic });
    return;
  }
  const state = message;
  states += 1;
  if (states <= 3) say({ state, timestamp_ns: timestamp.toString() });
  if (states === 3) {
    // Foxglove's Teleop panel publishes a Twist at a steady rate while a key is held.
    say({ sent: { linear_x: 0.6 } });
    publishTwist(0.6);
    twistTimer = setInterval(() => publishTwist(0.6), 100);
  }
  if (states === 3) odometryAtStart = state.odometry_m;
  // As Foxglove's Parameters panel asks, when the server has the capability.
  if (states === 3 && capabilities.includes("parameters")) client.getParameters([], "every");
  // Driven: forward, and 5 mm along the ground.
  const driven = state.direction === "forward" && state.odometry_m > odometryAtStart + 0.005;
  if (phase === "forward" && odometryAtStart !== null && driven) {
    phase = "stopping";
    clearInterval(twistTimer);
    say({ sent: { linear_x: 0 } });
    publishTwist(0);
  } else if (phase === "stopping" && state.direction === "none") {
    phase = "calling";
    say({ done: true, states, odometry_m: state.odometry_m });
    // Then the whole fleet's stop, as Foxglove's Service Call panel calls it.
    if (fleetStop === null) fail("no /fleet/stop service was advertised");
    client.sendServiceCallRequest({
      serviceId: fleetStop.id,
      callId: 7,
      encoding: "json",
      data: new TextEncoder().encode("{}"),
    });
  }
});

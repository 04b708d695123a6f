// Validate glTF / GLB files with the Khronos glTF validator (npm package gltf-validator,
// installed by .ci/run into the repository's node_modules) and print one JSON object:
// {"validator": VERSION, "reports": {PATH: REPORT, ...}}, REPORT being the validator's own
// report (issues.numErrors / numWarnings / numInfos / numHints and issues.messages).
//     node tests/meshing/gltf_validate.mjs FILE.glb [FILE.glb ...]
// Exit status: 0 when every file was read and validated (whatever it found), 1 when the
// validator could not read one (not glTF at all), 2 for a usage error.
import { readFileSync } from "node:fs";
import { basename } from "node:path";
import * as validator from "gltf-validator";

const files = process.argv.slice(2);
if (files.length === 0) {
  console.error("usage: node gltf_validate.mjs FILE.glb [FILE.glb ...]");
  process.exit(2);
}
const reports = {};
let failed = false;
for (const f of files) {
  try {
    // maxIssues 0: no limit; every issue is reported, hints and infos too
    reports[f] = await validator.validateBytes(new Uint8Array(readFileSync(f)), { uri: basename(f), maxIssues: 0 });
  } catch (e) {
    reports[f] = { error: String(e) };
    failed = true;
  }
}
console.log(JSON.stringify({ validator: validator.version(), reports }));
process.exit(failed ? 1 : 0);

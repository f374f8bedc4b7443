// Validate .glb files with the Khronos glTF-Validator (npm "gltf-validator", pinned in
// tools/package.json).  Usage: node tools/validate_gltf.mjs FILE.glb...
// Prints one JSON object per file: {file, errors, warnings, infos, messages}; exits 1
// when any file has an error or a warning.
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";

const require = createRequire(import.meta.url);
const validator = require("gltf-validator");

let bad = false;
for (const file of process.argv.slice(2)) {
  const report = await validator.validateBytes(new Uint8Array(readFileSync(file)), {
    uri: file,
    maxIssues: 50,
    externalResourceFunction: () => Promise.reject(new Error("external resources are not allowed")),
  });
  const issues = report.issues;
  const messages = issues.messages
    .filter((m) => m.severity <= 1)
    .map((m) => `${m.severity === 0 ? "error" : "warning"} ${m.code} ${m.pointer || ""}: ${m.message}`);
  console.log(JSON.stringify({ file, errors: issues.numErrors, warnings: issues.numWarnings,
    infos: issues.numInfos, messages }));
  if (issues.numErrors || issues.numWarnings) bad = true;
}
process.exit(bad ? 1 : 0);

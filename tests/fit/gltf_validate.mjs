// Validates a glTF binary with the Khronos validator (npm: gltf-validator), prints a summary.
import { createRequire } from "module";
import { readFileSync } from "fs";
import { execSync } from "child_process";
const root = execSync("npm root -g").toString().trim();
const require = createRequire(root + "/");
const validator = require("gltf-validator");
const data = new Uint8Array(readFileSync(process.argv[2]));
const report = await validator.validateBytes(data);
console.log(JSON.stringify({ errors: report.issues.numErrors, warnings: report.issues.numWarnings, messages: report.issues.messages.slice(0, 5) }));

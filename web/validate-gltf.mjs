// Validate a .glb or .gltf with the Khronos glTF validator (npm gltf-validator, pinned in package.json):
// prints the report's "issues" object as JSON (numErrors, numWarnings, numInfos, numHints, messages).
import { readFileSync } from 'node:fs';
import validator from 'gltf-validator';

const path = process.argv[2];
const report = await validator.validateBytes(new Uint8Array(readFileSync(path)), { maxIssues: 200 });
console.log(JSON.stringify(report.issues));

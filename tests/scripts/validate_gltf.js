// Validates a .glb/.gltf with the Khronos glTF validator (npm package gltf-validator) and
// prints its report as JSON on stdout. Exit status 0: no errors; 1: errors; 2: cannot run.
// Usage: NODE_PATH=<folder with node_modules/gltf-validator> node validate_gltf.js FILE
'use strict';
const fs = require('fs');
let validator;
try {
    validator = require('gltf-validator');
} catch (e) {
    console.error('cannot load gltf-validator: ' + e.message);
    process.exit(2);
}
const file = process.argv[2];
const data = new Uint8Array(fs.readFileSync(file));
validator.validateBytes(data, { maxIssues: 100 })
    .then((report) => {
        process.stdout.write(JSON.stringify(report.issues, null, 1) + '\n');
        process.exit(report.issues.numErrors === 0 ? 0 : 1);
    })
    .catch((e) => {
        console.error('validation failed: ' + e);
        process.exit(2);
    });

// Validates the glTF files named on the command line (see validate-gltf.sh); prints a JSON
// summary per file and exits 1 if any has an error.
const fs = require("fs");
const path = require("path");
const validator = require(path.join(__dirname, "..", ".tools", "gltf-validator", "node_modules",
    "gltf-validator"));

async function main(files) {
    if (files.length === 0) {
        console.error("usage: validate-gltf.sh FILE...");
        return 2;
    }
    let failed = false;
    for (const file of files) {
        const report = await validator.validateBytes(new Uint8Array(fs.readFileSync(file)));
        const issues = report.issues;
        failed = failed || issues.numErrors > 0;
        console.log(JSON.stringify({
            file,
            validator: report.validatorVersion,
            errors: issues.numErrors,
            warnings: issues.numWarnings,
            infos: issues.numInfos,
            hints: issues.numHints,
            messages: issues.messages.map((m) => `${m.severity} ${m.code} ${m.pointer || ""}: ${m.message}`),
            animations: report.info && report.info.animationCount,
            drawCalls: report.info && report.info.drawCallCount,
            triangles: report.info && report.info.totalTriangleCount,
        }, null, 1));
    }
    return failed ? 1 : 0;
}

main(process.argv.slice(2)).then((code) => process.exit(code), (err) => {
    console.error(err && err.message ? err.message : err);
    process.exit(2);
});

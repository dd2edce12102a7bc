// Runs a Python program in real MicroPython (the WebAssembly port, @micropython/micropython-webassembly-pyscript)
// for tests/test_export.py: node run_micropython.mjs PROGRAM.py; the program's output goes to stdout.
import { readFileSync } from "node:fs";
import { loadMicroPython } from "@micropython/micropython-webassembly-pyscript";

const source = readFileSync(process.argv[2], "utf8");
const chunks = [];
const mp = await loadMicroPython({ heapsize: 256 * 1024 * 1024, stdout: (line) => chunks.push(line) });
try {
  mp.runPython(source);
} catch (e) {
  process.stdout.write(chunks.join("\n") + "\n");
  process.stderr.write(String(e) + "\n");
  process.exit(1);
}
process.stdout.write(chunks.join("\n") + "\n");

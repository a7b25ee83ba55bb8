// Tokenise .hdsl files with a TextMate grammar, as VS Code does, and print the tokens as JSON.
//   node tokenize.mjs GRAMMAR.json FILE...
// Output: {"FILE": [[{"start": s, "end": e, "scopes": [...]}, ...] per line], ...}
import { readFileSync } from "node:fs";
import { createRequire } from "node:module";
import { dirname, join } from "node:path";

const require = createRequire(import.meta.url);
const vsctm = require("vscode-textmate");
const oniguruma = require("vscode-oniguruma");

const [grammarPath, ...files] = process.argv.slice(2);
if (!grammarPath || files.length === 0) {
  process.stderr.write("usage: node tokenize.mjs GRAMMAR.json FILE...\n");
  process.exit(2);
}

const wasm = readFileSync(join(dirname(require.resolve("vscode-oniguruma")), "onig.wasm"));
await oniguruma.loadWASM(wasm.buffer.slice(wasm.byteOffset, wasm.byteOffset + wasm.byteLength));

const registry = new vsctm.Registry({
  onigLib: Promise.resolve({
    createOnigScanner: (patterns) => new oniguruma.OnigScanner(patterns),
    createOnigString: (s) => new oniguruma.OnigString(s),
  }),
  loadGrammar: async () => vsctm.parseRawGrammar(readFileSync(grammarPath, "utf8"), grammarPath),
});

const grammar = await registry.loadGrammar("source.hdsl");
if (!grammar) {
  process.stderr.write(`cannot load the grammar ${grammarPath}\n`);
  process.exit(1);
}

const out = {};
for (const file of files) {
  const lines = readFileSync(file, "utf8").split("\n");
  let state = vsctm.INITIAL;
  const result = [];
  for (const line of lines) {
    const r = grammar.tokenizeLine(line, state);
    result.push(r.tokens.map((t) => ({ start: t.startIndex, end: t.endIndex, scopes: t.scopes })));
    state = r.ruleStack;
  }
  out[file] = result;
}
process.stdout.write(JSON.stringify(out));

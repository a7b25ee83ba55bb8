// The hdsl extension: a thin client that starts `hdslc lsp` and lets it do the work.
"use strict";

const vscode = require("vscode");
const { LanguageClient, TransportKind } = require("vscode-languageclient/node");

let client;

function activate(context) {
  const config = vscode.workspace.getConfiguration("hdsl");
  const command = config.get("server.command", "hdslc");
  const args = config.get("server.args", ["lsp"]);
  const serverOptions = { command, args, transport: TransportKind.stdio };
  const clientOptions = {
    documentSelector: [{ scheme: "file", language: "hdsl" }, { scheme: "untitled", language: "hdsl" }],
  };
  client = new LanguageClient("hdsl", "hdsl language server", serverOptions, clientOptions);
  client.start().catch((err) => {
    vscode.window.showErrorMessage(
      `hdsl: cannot start the language server (${command} ${args.join(" ")}): ${err.message}. ` +
        "Install it with `pip install 'hdsl[lsp]'` and set hdsl.server.command to that environment's hdslc."
    );
  });
  context.subscriptions.push({ dispose: () => (client ? client.stop() : undefined) });
}

function deactivate() {
  return client ? client.stop() : undefined;
}

module.exports = { activate, deactivate };

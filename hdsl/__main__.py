from hdsl.cli import entry

entry()

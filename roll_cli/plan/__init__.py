"""The plan language: AST, parser, instrumented interpreter, listener protocol."""

"""Artefacts generated from the registry: codegen.c (C), codegen.js, codegen.web (browser demo)."""

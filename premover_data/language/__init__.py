"""Instruction language: which words name which target, and the streaming prefixes built from them."""

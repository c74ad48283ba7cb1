"""Spoken instructions (the revision's speaking condition, arXiv 2605.12160, Appendix D): synthesis at a
target speaking rate (synthesis.py), streaming recognition with its revisable partial hypotheses and each word's
arrival (recognition.py). Offline by default: Debian's flite and pocketsphinx's English model, which ships in its
wheel. stages/speech.py runs them over a benchmark's instructions."""

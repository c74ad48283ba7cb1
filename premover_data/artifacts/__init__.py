"""One reader per stage output (frames, prefixes, the hidden cache, the heads): `open(folder)` checks the folder's
meta/info.json, its stage and schema version, and that every shard it lists is there and carries the fingerprint
the run recorded for it; stages and `show` read their inputs only through these."""

"""A trigram language model of the benchmarks' own instructions, in ARPA's text format, for the recogniser
(`--language-model instructions`): every packaged LIBERO and VLA-Arena instruction, padded with <s> and </s>,
absolute discounting (D = 0.5) with backoff to the lower order, the vocabulary the instructions' own words (so the
recogniser can hear nothing else). Built from the instructions it is then measured on: its word error rate is the
closed-domain one, a bound rather than a held-out measurement."""

from __future__ import annotations

import math
from collections import Counter

DISCOUNT = 0.5
ORDER = 3


def benchmark_instructions() -> list[str]:
    """Every packaged instruction's words, lower case, no punctuation: LIBERO's five suites and every VLA-Arena
    task (each level)."""
    from premover_data.language.hypotheses import word_key
    from premover_data.rollout.delivery import instruction_words
    from premover_data.rollout.tasks import suite_tasks
    from premover_data.sources.vla_arena import default_tasks_root, task_bddl_files

    arena = sorted({f"{f.parent.parent.name}/{f.parent.name}" for f in task_bddl_files(default_tasks_root())})
    suites = ("libero_spatial", "libero_object", "libero_goal", "libero_10", "libero_90", *arena)
    return sorted({" ".join(word_key(w) for w in instruction_words(t.instruction)) for s in suites
                   for t in suite_tasks(s)})


def arpa(sentences: list[str], order: int = ORDER, discount: float = DISCOUNT) -> str:
    """The backoff n-gram model of `sentences` (whitespace-split words) as ARPA text."""
    counts: list[Counter] = [Counter() for _ in range(order + 1)]
    for sentence in sentences:
        words = ["<s>", *sentence.split(), "</s>"]
        for n in range(1, order + 1):
            for i in range(len(words) - n + 1):
                counts[n][tuple(words[i:i + n])] += 1
    total = sum(c for (w,), c in counts[1].items() if w != "<s>")
    prob: dict[tuple, float] = {g: c / total for g, c in counts[1].items() if g != ("<s>",)}
    backoff: dict[tuple, float] = {}
    for n in range(2, order + 1):
        seen: dict[tuple, list[tuple]] = {}
        for gram in counts[n]:
            seen.setdefault(gram[:-1], []).append(gram)
        for history, grams in seen.items():
            mass = sum(counts[n][g] for g in grams)
            for g in grams:
                prob[g] = (counts[n][g] - discount) / mass
            left = discount * len(grams) / mass
            lower = sum(backed_off(g[1:], prob, backoff) for g in grams)
            backoff[history] = left / (1.0 - lower) if lower < 1.0 else 1.0

    def line(gram: tuple) -> str:
        p = "-99" if gram == ("<s>",) else f"{math.log10(prob[gram]):.6f}"
        weight = f"\t{math.log10(backoff[gram]):.6f}" if gram in backoff and len(gram) < order else ""
        return f"{p}\t{' '.join(gram)}{weight}"

    orders = [sorted(counts[n]) for n in range(1, order + 1)]
    out = ["\\data\\", *(f"ngram {n}={len(grams)}" for n, grams in enumerate(orders, 1)), ""]
    for n, grams in enumerate(orders, 1):
        out += [f"\\{n}-grams:", *(line(g) for g in grams), ""]
    return "\n".join([*out, "\\end\\", ""])


def backed_off(gram: tuple, prob: dict, backoff: dict) -> float:
    """P(last word | the words before) under the backoff model so far."""
    if gram in prob:
        return prob[gram]
    if len(gram) == 1:
        return 0.0
    return backoff.get(gram[:-1], 1.0) * backed_off(gram[1:], prob, backoff)

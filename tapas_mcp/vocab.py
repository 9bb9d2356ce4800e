"""Names compared the one way: word tokens and a normalised spelling (stdlib only; the bottom layer).

Every place that compares names written by different authors (a generated model's ``onTable`` and
a world's ``on-table``, a plan's ``pick_up`` and the ground truth's ``pickup``, a plan argument
``Blue_Block`` and a world object ``blue``) uses these two functions, so one rule holds everywhere:

* :func:`tokens`: the words of a name, lower case. A name splits at every character that is not a
  letter or a digit (``_``, ``-``, spaces, ``?`` ...) and at a camelCase boundary (a lower-case
  letter or a digit followed by an upper-case letter: ``putBlockOnto`` -> put, block, onto;
  ``block1Top`` -> block1, top; and the end of an upper-case run before a capitalised word:
  ``UPTypeError`` -> up, type, error). Digits stay with the letters before them (``block1``, ``tile``
  ``1`` ``1`` for ``tile_1-1``): a number names *which* object, so ``red1`` and ``red2`` never
  become the same word.
* :func:`normalise`: the tokens joined by ``sep``. With the default ``sep=""`` it is the key two
  names are equal under (``onTable`` == ``on-table`` == ``on_table`` == ``OnTable`` == ``ontable``;
  ``pick_up`` == ``pickup``); it survives a reader that lower-cased the name first (PDDL readers do),
  which a separator-keeping spelling does not. ``sep="-"`` is the worlds' spelling of a name
  (``On_Table`` -> ``on-table``), ``sep="_"`` keeps the word boundaries when collapsing them would
  merge different names (``tile_1-1`` vs ``tile_11``).

What a caller does on top (stop words, plural ``s``, synonym tables) is its own matching rule, not a
second spelling of names.
"""

from __future__ import annotations

import re

__all__ = ["normalise", "tokens"]

_CAMEL = re.compile(r"(?<=[a-z0-9])(?=[A-Z])|(?<=[A-Z])(?=[A-Z][a-z])")
_SEPARATORS = re.compile(r"[\W_]+")


def tokens(name: object) -> list[str]:
    """``putBlockOnto`` / ``put-block_onto`` / ``Put Block Onto`` -> ``['put', 'block', 'onto']``."""
    return [t for t in _SEPARATORS.split(_CAMEL.sub(" ", str(name)).lower()) if t]


def normalise(name: object, sep: str = "") -> str:
    """The tokens of ``name`` joined by ``sep``: ``normalise('Pick_Up') == normalise('pickUp') == 'pickup'``;
    ``normalise('On_Table', '-') == 'on-table'``."""
    return sep.join(tokens(name))

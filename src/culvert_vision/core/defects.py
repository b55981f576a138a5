"""The defect vocabulary: one table from which every room reads its kinds.

Each row of :data:`VOCABULARY` is one closed-vocabulary kind, as recorded in run folders,
scene files and v2 answers. What reads it:

- ``vlm.schemas``: the ``kind`` enum of the v2 answers (:data:`ANSWER_KINDS`, the kinds and
  ``"other"``);
- ``vlm.prompts``: the ``{{defect_kinds}}`` token of a prompt file, filled with the same enum
  when the file is loaded (:func:`kind_enum_text`);
- ``condition.vocabulary`` and ``condition.config``: the kinds a finding may be coded as, the
  keyword kind each one refines, and the check that an agency's condition config names only
  kinds of this table (its AASHTO/PACP codes are keyed by the kind's name);
- ``sim``: the kinds a scene file may hold (those with a ``sim_look``), how the sim-oracle
  names them, which lie on the invert; the renderer paints each with its look.

Adding a kind is one row here, its codes in the condition config (an agency's data, which no
table can invent) and, for the simulator, a ``sim_look``: an existing look or a new painter in
``sim/render.py``. Names never change once recorded: runs and journals store them.
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class KindEntry:
    """One kind of the vocabulary.

    ``name`` is the recorded string; ``label`` how a report and an inspector name it;
    ``keyword`` the keyword kind of :mod:`culvert_vision.core.kinds` whose text falls back to
    this kind (None: reached only by a v2 answer or a refinement of the text); ``sim_look`` the
    simulator's rendering of the kind (None: not simulated); ``sim_phrase`` the first words of
    a sim-oracle rationale (default: the label); ``invert``: lies on the invert (on the water
    surface when there is standing water); ``om``: an operation-and-maintenance observation,
    not a structural defect; ``width``: has a physical width (a crack's, a joint's open gap).
    """

    name: str
    label: str
    keyword: str | None = None
    sim_look: str | None = None
    sim_phrase: str | None = None
    invert: bool = False
    om: bool = False
    width: bool = False

    @property
    def phrase(self) -> str:
        """How the sim-oracle names the kind."""
        return self.sim_phrase or self.label


#: The closed vocabulary, in its order (the schemas' enum, the prompts', the coding's).
VOCABULARY: tuple[KindEntry, ...] = (
    KindEntry("rust_staining", "rust staining", "rust", "rust_staining"),
    KindEntry(
        "corrosion_section_loss",
        "corrosion with section loss",
        "corrosion",
        "corrosion_section_loss",
    ),
    KindEntry("spalling", "spalling", "spall", "spalling"),
    KindEntry("exposed_rebar", "exposed reinforcement"),
    KindEntry("cracking", "cracking", "crack", "cracking", width=True),
    KindEntry(
        "seepage_wet_staining",
        "seepage with wet staining",
        "seepage",
        "seepage_wet_staining",
        sim_phrase="seepage with dark wet staining",
    ),
    KindEntry(
        "efflorescence",
        "efflorescence",
        "efflorescence",
        "efflorescence",
        sim_phrase="efflorescence (white mineral deposits)",
    ),
    KindEntry("joint_separation", "joint separation", "joint", "joint_separation", width=True),
    KindEntry("joint_offset", "joint offset", None, "joint_offset", width=True),
    KindEntry(
        "deformation",
        "deformation",
        "deformation",
        "deformation",
        sim_phrase="deformation of the barrel",
    ),
    KindEntry("mortar_breakdown", "mortar breakdown"),
    KindEntry("split_stone", "split or spalled stone"),
    KindEntry("displaced_stone", "displaced stone"),
    KindEntry("abrasion", "abrasion"),
    KindEntry("settlement", "settlement"),
    KindEntry("scour", "scour"),
    KindEntry("impact_damage", "damage"),
    KindEntry(
        "debris_invert",
        "debris on the invert",
        "debris",
        "debris_invert",
        invert=True,
        om=True,
    ),
    KindEntry("ice_invert", "ice on the invert", None, "ice_invert", invert=True, om=True),
)

#: What an answer gives when no kind of the vocabulary fits.
OTHER = "other"

#: The vocabulary's names, in order.
KIND_NAMES: tuple[str, ...] = tuple(k.name for k in VOCABULARY)

#: The enum of a v2 answer's ``kind``: the vocabulary, then "other".
ANSWER_KINDS: tuple[str, ...] = (*KIND_NAMES, OTHER)

#: The kinds the simulator can place in a scene (those with a look), in vocabulary order.
SIM_KINDS: tuple[str, ...] = tuple(k.name for k in VOCABULARY if k.sim_look)

#: Kinds with a physical width: a crack's width, a joint's open gap.
WIDTH_KINDS: frozenset[str] = frozenset(k.name for k in VOCABULARY if k.width)

#: Kinds that lie on the invert (on the water surface when there is standing water).
INVERT_KINDS: frozenset[str] = frozenset(k.name for k in VOCABULARY if k.invert)

#: Operation-and-maintenance observations: no element state, re-imaged but not measured.
OM_KINDS: frozenset[str] = frozenset(k.name for k in VOCABULARY if k.om)


def kind_entry(name: str) -> KindEntry:
    """The row of ``name``; KeyError naming the vocabulary when there is none."""
    for k in VOCABULARY:
        if k.name == name:
            return k
    raise KeyError(f"{name!r} is not a kind of the vocabulary ({', '.join(KIND_NAMES)})")


def base_kind_of_keyword(keyword: str) -> str | None:
    """The vocabulary kind a keyword kind of ``core.kinds`` falls back to (None: none)."""
    return next((k.name for k in VOCABULARY if k.keyword == keyword), None)


#: How wide the shipped prompt files are wrapped (the enum is filled to the same width).
PROMPT_WIDTH = 94


def kind_enum_text(prefix: str, suffix: str = "", width: int = PROMPT_WIDTH) -> str:
    """The answer enum (``"rust_staining", ..., "other"``) as prompt text: ``prefix`` before
    the first name, ``suffix`` after the last, filled greedily to ``width`` columns with the
    continuation lines indented like ``prefix``. One line per wrapped line, no final newline."""
    words = [f'"{k}",' for k in ANSWER_KINDS[:-1]] + [f'"{ANSWER_KINDS[-1]}"{suffix}']
    indent = prefix[: len(prefix) - len(prefix.lstrip())]
    lines = [prefix + words[0]]
    for w in words[1:]:
        if len(lines[-1]) + 1 + len(w) <= width:
            lines[-1] += " " + w
        else:
            lines.append(indent + w)
    return "\n".join(lines)

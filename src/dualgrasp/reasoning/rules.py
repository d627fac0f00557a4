"""The rules reasoner: the offline, deterministic default, a rule-based stand-in for a VLM.

What it is, honestly: a few hundred lines of hand-written rules. It reads the **words** of the
task sentence and the **geometry** the planner attaches to every request (each object's box
extent and position, and per grid cell its point count, heights above the table, distance from
the object's vertical axis and thickness). It never looks at an image: ``request.image`` is
ignored. No network, no randomness: the same requests always get the same answers. Every
exchange is recorded in :attr:`RulesReasoner.transcript` with the rule that fired as the
``response``, so a report can say *why*.

It knows what its vocabulary knows (:data:`KINDS`: household objects and tools with synonyms)
and a small lexicon of role words. Outside that it falls back to geometry (size, position) and
to generic part rules; a sentence whose object nouns are all unknown gets the nouns after "the"/"a".
It does not read colours, left/right positions in words ("the cup on the left"), negations or
several steps of a plan.

Object extraction (:meth:`RulesReasoner.extract_objects`)
    The vocabulary nouns of the sentence in order of mention, lowercased, singular, keeping the
    user's noun phrase when the vocabulary has it ("water bottle" stays "water bottle"; its kind is
    ``bottle``, see :func:`kind_of`). Contents and things that are not grasped (vegetables, water,
    soup, the table, the person, the robot) are not in the vocabulary, so they are never listed; part
    words (cap, handle, knob...) are parts of the object, not objects. A noun that is also a verb
    ("brush", "drill", "cover", "hand") at the start of a clause is read as the verb. Duplicate names
    are listed once. No object is implied by the words: "open the pot" names the pot only. The lid
    comes from the geometry (:func:`lids_to_find`, :func:`lid_on`, :func:`lid_knob`, used by the
    planner after grounding): when the task lifts a pot's lid (a kind whose lid is an object of its
    own) and no lid is named, a lid-sized proposal resting on the pot's top (its centre over the
    pot's footprint, its bottom within a quarter of the pot's height under the top) is ``"lid"``;
    else a knob on the pot's own proposal (points over the middle of its footprint, within half its
    radius of the axis, standing above its top surface by more than 5 % of its radius) shows the lid
    on it, one cluster, and ``"lid"`` shares that proposal; else the pot is opened alone (one hand
    holds, one takes its top), with a warning that no lid was seen.

Allocation (:meth:`RulesReasoner.allocate`)
    Each object's role comes from the words before its mention in the same clause: the preposition
    that introduces it ("with"/"using": the instrument; "from"/"out of": the source; "into", "in",
    "on", "onto", "to", "off"...: a place) and the nearest verb (classes: pour, fill, open, hold,
    active tool verbs, transport, hand-over, use). The dominant right arm takes the tool or the
    active role, the left arm holds, steadies or receives. Explicit "left/right hand/arm" and
    "both hands" in the sentence win over everything.

    One object, first rule that applies: explicit arm; opening/closing (open, unscrew, uncap,
    twist..., or "take/remove/pull/lift the cap/lid/cork") an object with a cap or lid (bottle, jar,
    can, box, a pot whose lid is not a separate object) -> bimanual (one hand holds, one turns or
    lifts); a tool kind (fork, broom, drill...) -> right; the instrument ("with the Y") -> right; a
    kind carried with two hands (tray, stool, chair, box, basket) unless it measures under 0.15 m ->
    bimanual; a pot picked up, lifted, carried, moved or handed over -> bimanual; a hold/steady/keep
    verb -> left; wide (longest horizontal > 0.25 m and shorter > 0.07 m) or bulky (box volume > 6
    litres), unless a one-hand kind (a pan by its handle, a kettle...) -> bimanual; a place or the
    thing filled (receives) -> left; an active, pouring or hand-over verb, or the source -> right;
    otherwise position: y > 0 (the robot's left) -> left, else right.

    Several objects: a role score each: instrument or the object of "use" +3; source of pouring or
    filling, or the thing poured +2 (the source of other verbs, "take the cup from the tray", -1);
    a place -2; held -3; filled -2; the object of an active verb -1 when there is an instrument
    (it is acted upon) else +1; the object of transport or hand-over +1; a lid/cover with a container
    among the objects +2 and that container -1 (the left hand holds the pot, the right lifts the lid);
    a tool kind +0.5. The highest score -> right, the lowest -> left (others by position); a tie ->
    the one further to the robot's right (smaller y) -> right.

Cells (:meth:`RulesReasoner.select_cells`)
    From the cell geometry only, by the object's kind (from its name) and each hand's role. Only
    cells with points; "solid" cells (>= 10 % of the fullest cell's points) are preferred. H is the
    object's height (the highest cell top).

    - **top part** (cap, lid knob, a jar's lid): the highest top near the axis: max ``top/H - 0.5
      radial/r_max``. A lid/cover alone always uses it (the knob).
    - **body** (a bottle or jar held, poured from or opened): mid-height (cell mid-height near 0.4 H),
      populated and wide, never a cell that is only the top (neck, cap).
    - **handle** (cup, kettle, pan; a single hand on a pot or tray): a thin protrusion: a cell with
      >= 5 % of the fullest cell's points (a handle fills a small cell only partly), radial >= max(0.6 r_max, 1.15 x the median radial: beyond the body's silhouette),
      thickness <= 0.6 x the 75th percentile, and its centre within 0.6 of the half-width from the
      object's long axis (a side handle is at an end of that axis; a rectangular body's corners,
      as far and as thin, are off it); on a two-handled object only one on the hand's side
      (left hand: larger y). Falls back to the body (cup) or to the hand's side. A single hand on a
      pot never takes a cell that is only its top (reaching the top 20 % of the height, not the
      lower 35 %) and, when a knob shows a lid on it (the highest cell nearer the axis than the
      median cell and above the typical cell top by more than 5 % of the object's radius, half its
      shorter side), no cell whose points crowd at its top
      (mean height past 65 % of the cell's span): with a lid on, those are the lid. When no
      handle is seen there and the planner says the side cell's grasps do not hold the pot, naming
      the cells where reachable grasps that hold are, the hand takes the one of those most to its
      side that is not the lid's middle (a handle seen beyond the pot shares its cell with the
      lid's rim and reads as "only top").
    - **tool handle end** (fork, spoon, knife, spatula, whisk, broom/brush, hammer, screwdriver lying on
      the table): the long axis from the cell centres; the two end thirds are compared: the working
      end is the wider one (for a screwdriver the thinner one: its handle is the thick end) and, for
      cutlery, spatulas and screwdrivers, the flatter (lower) one, for brushes, whisks and hammers the taller one or
      the one on the table (a broom's handle is raised). The handle end is the other one; in it the
      fullest cell, furthest from the working end.
    - **drill grip**: the pistol grip below the body, found from the drill's layers: at 24 heights,
      the extent along the main horizontal axis of the cells that reach that height; the body is
      the highest run of heights at least 60 % as long as the longest; the grip is the waist below
      it (the heights where the extent is least, within a quarter of the range, the run around
      their middle); below it a base (battery) or nothing. Then max ``-4 |mid - g| -
      thickness/t_max + n/n_max`` (g the waist's middle, as a fraction of H), never a cell that is
      only body (bottom at or above the body band's bottom), less 0.5 for a cell only under the
      waist. No height is a simulated drill's: a grip centred at 0.3 or 0.57 of the height, a short
      fat grip under a long body and a drill with no battery are tested
      (``tests/test_rules_reasoner.py``).
    - **wall** (bowl, basket, plate held by one hand): a high cell near the rim on the hand's side
      (in the footprint's outer ring, radial >= 0.6 r_max: not the inside or what lies in it).
    - **carrying with both hands** (pot, tray, stool, box, any bimanual object not being opened):
      the lateral extremes along base y, each hand on its own side: among the solid cells (for a
      stool or chair only those at the seat: the widest horizontal layer, the height within H/8 of
      which the cells' mean point heights gather the most points; the seat's cells reach that layer),
      the left hand the largest ``(y - y_c) / half_span + 0.1 handle + 0.3 n / n_max - 0.1 at_table``,
      the right hand the same with -y: a thin protrusion (handle), a fuller cell (a round body's
      silhouette strip looks thin too) or a raised one (not a tray's foot) wins a near tie; on a
      stool a cell reaching below half the seat's height (down a leg) loses 0.15, one reaching
      H/16 above the seat (up a chair's back) 0.3.
    - **opening with both hands**: the right hand on the top part, the left hand on the body (a pot:
      its handle on the +y side, else the body's side, below the lid).
    - both hands: the second hand's cell (the body's when opening, the right hand's when carrying)
      lies at least the request's ``min_hand_distance`` from the first's, centre to centre, when
      any allowed cell does (the pair choice needs the grasps that far apart).
    - otherwise: the most populated cell nearest the axis (max ``n/n_max - radial/r_max``).

    ``variant="paper"`` changes bimanual answers only: the two solid cells most separated along
    the object's longest horizontal direction (from the cell centres), the left hand on the one
    with the larger y: balanced, and wrong for opening (it gives two body cells, no cap).
    ``feedback`` naming cells ("cell 5", "cells 3 and 4", the planner's "cell(s) ['3']") excludes
    them from the next choice of the hand it names (both hands if it names none) when other
    candidates remain; the paper variant's single balanced pair does not change. A clause saying
    grasps exist in cells (the planner's "reachable grasps exist in cell(s) ['8', '24'] for the left
    hand") offers them instead: the hand's rule is applied among those first. A single hand holding
    a pot under its lid, when the filters relax, prefers a cell that is mostly lid to one that is
    only lid (the knob the other hand lifts), and never takes the lid's middle (a cell that is only
    the top, within half the largest radial distance of the axis), even when the feedback offers
    nothing else (:attr:`_Choice.required`: grasps there would lift the lid). A clause saying the
    grasps in the cells it names "do not hold" (the planner's re-ask when a region holds only grasps
    whose pads fail) moves the hand only where its rule allows for the task
    (:attr:`_Choice.alternative`): a one-handled vessel to another cell of it that is not only its
    top, the farthest and thinnest first (a handle the protrusion test missed), a body hand to another
    body cell, among the cells offered; every other rule, and both hands of a bimanual one, keep
    their cells (the part the task needs: a cap, a knob, a tool's handle end). A clause asking for other
    cells "if the task allows" (the planner's re-ask when the arms left a pair with a grasp that does
    not hold) moves the hand only to an offered cell its own rule allows (``_Choice.allowed``, and
    ``required``), else it keeps its cell: the planner has a pair already, and a hand moved off the
    part the task needs (a bottle's body to its neck) is worse than a weaker grasp on it.

Grounding (:meth:`RulesReasoner.ground`)
    A size prior per kind (ranges of longest horizontal side, shorter side and height, tolerant of
    partial views) gives a cost per (name, mark): the sum of the log-ratio distances outside the
    ranges (the height taken as the box's, or up to its top above the lowest mark's bottom, whichever
    fits: a raised box may be the visible top of something standing on the table, a stool's seat over
    its legs), +0.5 for a non-lid, non-seat whose bottom is raised above the lowest mark's (it sits on
    something; a seat is raised by its legs, often proposals of their own),
    +0.3 for a lid on the table. A minimum-weight bipartite matching (:func:`_assign`) assigns names to
    distinct marks at the least total cost, among the marks within :data:`GROUNDING_MARGIN` (ln 2: a
    factor of 2 off the prior in all); within the margin the assignment also weighs a top that reads
    closed for a kind with an open top (:attr:`Kind.open_top`, :data:`TOP_MISMATCH_COST`), a round body
    without a side handle for a name of a kind with one (:attr:`Kind.handles` 1, not a glass:
    :data:`HANDLE_MISSING_COST`; a can and a mug have one size; half of it for a body whose handle
    cannot be measured, :data:`HANDLE_UNMEASURED_COST`) and the distance from the kind's typical
    size (:data:`TYPICAL_SIZE_WEIGHT`, the height at twice a horizontal side's weight:
    :data:`TYPICAL_SIDE_WEIGHTS`). A name with no mark within the margin, or whose fitting marks
    the other names took, is *not found*: its answer has ``mark`` None and a reason naming the closest
    mark and its size, and the planner gives it no arm (a warning says why). A lid/cover whose
    container is also named takes a free mark only if one fits it better than sharing (cost 0.7): a
    lid touching its pot is one proposal. A name the vocabulary does not know has no size to check:
    it takes the one mark left over when exactly one is (and it is the only unknown name), and is
    otherwise not found rather than guessed. :func:`unknown_words` lists the task words the rules
    have no meaning for (``dualgrasp plan`` prints them).
"""

from __future__ import annotations

import logging
import math
import re
import time
from dataclasses import dataclass

import numpy as np

from dualgrasp.reasoning.base import (
    AllocationRequest,
    CellRequest,
    GroundingRequest,
    ObjectSummary,
    ReasonerError,
    Transcript,
)
from dualgrasp.reasoning.schemas import (
    AllocationAnswer,
    CellAnswer,
    GroundingAnswer,
    ObjectArm,
    ObjectMark,
    ObjectsAnswer,
)
from dualgrasp.reasoning.validate import check_allocation, check_cells, check_grounding

__all__ = ["RulesReasoner", "Kind", "KINDS", "kind_of", "lids_to_find", "lid_on", "lid_knob"]

logger = logging.getLogger(__name__)

Range = tuple[float, float]


# ----------------------------------------------------------------------------------------------
# Vocabulary


@dataclass(frozen=True)
class Kind:
    """What the rules know about one kind of object.

    Attributes:
        name: The kind ("bottle").
        synonyms: Nouns and noun phrases that name it, singular, lowercase.
        prior: Plausible (longest horizontal, shorter horizontal, height) ranges, metres.
        tool: Used by the dominant hand (alone: the right arm).
        handle_end: For a tool lying on the table: its handle is the ``"thin"`` or ``"thick"`` end.
        flat_head: The working end of the lying tool is flat (lower than the handle).
        grip: A pistol grip under a body (drill).
        upright: Stands on its whole base, its sides rising from it without narrowing under a
            wider upper part (a bottle, a jar, a can, a box): a candidate whose side profile shows a
            pistol grip (:data:`GRIP_SHOWN`) is less likely it.
        two_hands: Carried with two hands (tray, stool, box, basket).
        transport_two_hands: Two hands to pick it up or carry it, one may hold it still (pot).
        openable: Has a cap or lid on top; opening it takes one hand to hold and one to turn or lift.
        cover: A lid or cover (goes on a container).
        container: Can take a cover.
        handles: 1: one side handle (cup, kettle, pan); 2: one at each end (pot, tray).
        one_hand: One hand suffices even when it is long or wide.
        seat: Carried by the edges of its top (stool, chair).
        wall: Held by its wall or rim (bowl, basket, plate).
        open_top: Seen from above, its inside lies below its rim (a bowl, a basket): a candidate
            whose top reads closed (the rim rise, :func:`dualgrasp.geometry.descriptors.rim_rise`)
            is less likely it. Not the reverse: on the real captures, closed objects seen from one
            side (books, a tissue box on a shelf) can read open. A cup is not marked: it is often
            seen from the side, and some have lids.
    """

    name: str
    synonyms: tuple[str, ...]
    prior: tuple[Range, Range, Range]
    tool: bool = False
    handle_end: str | None = None
    flat_head: bool = False
    grip: bool = False
    upright: bool = False
    two_hands: bool = False
    transport_two_hands: bool = False
    openable: bool = False
    cover: bool = False
    container: bool = False
    handles: int = 0
    one_hand: bool = False
    seat: bool = False
    wall: bool = False
    open_top: bool = False


KINDS: tuple[Kind, ...] = (
    Kind("bottle", ("bottle", "flask", "water bottle", "wine bottle", "plastic bottle", "thermos", "canteen"),
         ((0.03, 0.12), (0.02, 0.12), (0.12, 0.40)), openable=True, container=True, upright=True),
    Kind("cup", ("cup", "mug", "glass", "teacup", "tea cup", "coffee cup", "coffee mug", "tumbler", "beaker"),
         ((0.05, 0.16), (0.03, 0.12), (0.05, 0.16)), container=True, handles=1, one_hand=True),
    Kind("pot", ("pot", "saucepan", "sauce pan", "casserole", "cooking pot", "stockpot", "stock pot"),
         ((0.16, 0.50), (0.10, 0.36), (0.06, 0.24)), transport_two_hands=True, openable=True, container=True,
         handles=2),
    Kind("lid", ("lid", "cover", "pot lid"), ((0.10, 0.36), (0.08, 0.36), (0.004, 0.06)), cover=True),
    Kind("bowl", ("bowl", "container", "dish", "mixing bowl", "salad bowl", "basin"),
         ((0.10, 0.32), (0.07, 0.32), (0.03, 0.12)), container=True, wall=True, open_top=True),
    Kind("fork", ("fork",), ((0.12, 0.26), (0.008, 0.05), (0.002, 0.035)),
         tool=True, handle_end="thin", flat_head=True, one_hand=True),
    Kind("spoon", ("spoon", "ladle", "teaspoon", "tablespoon", "wooden spoon"),
         ((0.12, 0.35), (0.01, 0.08), (0.002, 0.05)), tool=True, handle_end="thin", flat_head=True, one_hand=True),
    Kind("knife", ("knife", "kitchen knife", "bread knife"), ((0.15, 0.35), (0.01, 0.05), (0.002, 0.035)),
         tool=True, handle_end="thin", flat_head=True, one_hand=True),
    Kind("spatula", ("spatula", "turner"), ((0.2, 0.40), (0.03, 0.10), (0.005, 0.05)),
         tool=True, handle_end="thin", flat_head=True, one_hand=True),
    # A whisk's working end is its balloon of wire loops: lying on the table it is wider and taller
    # than the handle, so the handle is the thinner, lower end (no flat head, as for a brush).
    Kind("whisk", ("whisk", "balloon whisk", "wire whisk", "egg whisk"), ((0.2, 0.45), (0.03, 0.10), (0.015, 0.10)),
         tool=True, handle_end="thin", one_hand=True),
    Kind("broom", ("broom", "hand broom", "brush", "hand brush", "dust brush", "scrub brush", "scrubbing brush"),
         ((0.16, 0.45), (0.03, 0.10), (0.02, 0.08)), tool=True, handle_end="thin", one_hand=True),
    Kind("drill", ("drill", "power drill", "cordless drill", "electric drill", "drill driver", "impact driver",
                   "electric screwdriver"),
         ((0.12, 0.32), (0.03, 0.10), (0.12, 0.30)), tool=True, grip=True, one_hand=True),
    Kind("screwdriver", ("screwdriver",), ((0.12, 0.30), (0.01, 0.05), (0.01, 0.05)),
         tool=True, handle_end="thick", flat_head=True, one_hand=True),
    Kind("hammer", ("hammer", "mallet"), ((0.2, 0.40), (0.02, 0.14), (0.02, 0.06)),
         tool=True, handle_end="thin", one_hand=True),
    Kind("pen", ("pen", "pencil", "marker"), ((0.10, 0.20), (0.005, 0.03), (0.005, 0.03)), tool=True, one_hand=True),
    Kind("tray", ("tray", "platter", "serving tray", "baking tray", "baking sheet"),
         ((0.30, 0.70), (0.18, 0.50), (0.01, 0.09)), two_hands=True, handles=2),
    Kind("stool", ("stool", "chair", "step stool", "footstool"), ((0.22, 0.50), (0.18, 0.50), (0.15, 0.55)),
         two_hands=True, seat=True),
    Kind("box", ("box", "crate", "carton", "cardboard box", "toolbox", "tool box"),
         ((0.10, 0.60), (0.08, 0.50), (0.05, 0.45)), two_hands=True, openable=True, container=True,
         upright=True),
    Kind("basket", ("basket",), ((0.20, 0.60), (0.15, 0.50), (0.10, 0.40)), two_hands=True, wall=True,
         open_top=True),
    Kind("jar", ("jar", "pickle jar", "jam jar"), ((0.05, 0.15), (0.04, 0.15), (0.06, 0.22)),
         openable=True, container=True, upright=True),
    Kind("can", ("can", "tin", "soda can"), ((0.04, 0.10), (0.03, 0.10), (0.06, 0.20)), openable=True,
         upright=True),
    Kind("kettle", ("kettle", "teapot", "jug", "pitcher"), ((0.14, 0.32), (0.10, 0.25), (0.12, 0.32)),
         container=True, handles=1, one_hand=True),
    Kind("pan", ("pan", "frying pan", "skillet", "wok"), ((0.25, 0.55), (0.15, 0.36), (0.02, 0.12)),
         container=True, handles=1, one_hand=True),
    Kind("plate", ("plate", "saucer"), ((0.12, 0.32), (0.12, 0.32), (0.01, 0.05)), one_hand=True, wall=True),
    Kind("bag", ("bag", "handbag", "backpack"), ((0.15, 0.60), (0.05, 0.40), (0.10, 0.50)), one_hand=True),
    Kind("book", ("book", "notebook"), ((0.12, 0.35), (0.08, 0.28), (0.01, 0.07)), one_hand=True),
    Kind("sponge", ("sponge", "cloth", "rag", "towel"), ((0.06, 0.30), (0.04, 0.20), (0.005, 0.06)), one_hand=True),
    Kind("cutting board", ("cutting board", "chopping board"), ((0.20, 0.50), (0.15, 0.40), (0.01, 0.05))),
    Kind("phone", ("phone", "remote", "remote control"), ((0.10, 0.22), (0.04, 0.10), (0.005, 0.03)), one_hand=True),
    # Everyday objects of the real captures' kind (tote and desk clutter), with real-world sizes.
    Kind("flashlight", ("flashlight", "torch", "led flashlight"), ((0.08, 0.35), (0.02, 0.07), (0.02, 0.07)),
         one_hand=True),
    Kind("scissors", ("scissors", "scissor", "shears"), ((0.12, 0.30), (0.04, 0.12), (0.005, 0.04)),
         one_hand=True),
    Kind("toothbrush", ("toothbrush",), ((0.14, 0.22), (0.01, 0.04), (0.01, 0.04)), one_hand=True),
    Kind("tape", ("tape", "tape roll", "duct tape", "roll of tape"), ((0.05, 0.16), (0.05, 0.16), (0.01, 0.06)),
         one_hand=True),
    Kind("glove", ("glove", "mitten"), ((0.15, 0.32), (0.07, 0.16), (0.01, 0.06)), one_hand=True),
    Kind("sock", ("sock", "socks"), ((0.10, 0.35), (0.05, 0.20), (0.01, 0.10)), one_hand=True),
    Kind("tissue box", ("tissue box", "kleenex box", "tissues"), ((0.10, 0.28), (0.10, 0.14), (0.08, 0.14)),
         one_hand=True, upright=True),
    Kind("ball", ("ball", "globe", "die", "dice"), ((0.03, 0.40), (0.03, 0.40), (0.03, 0.40)), one_hand=True),
)

#: A name is grounded only on a candidate whose box is off its kind's size prior by at most this
#: cost (the sum of the log-ratios outside the ranges, plus the raised/lid terms): a factor of 2
#: in all. Beyond it the name is reported as not found, never assigned.
GROUNDING_MARGIN = math.log(2.0)

#: A handle's cell centre lies within this fraction of the object's half-width (its shorter
#: horizontal side) from its long axis (:meth:`_Cells.protrusions`).
HANDLE_AXIS_FRACTION = 0.6
#: ... and reaches at least this share of the object's height: side handles are fixed at or near
#: the rim (:meth:`_Cells.protrusions`).
HANDLE_TOP_FRACTION = 0.5

#: Among the candidates within the margin, the assignment also weighs evidence that never makes a
#: name found or not found (the margin alone does): for a kind with an open top (:attr:`Kind.open_top`),
#: a candidate whose top reads closed (rim rise below :data:`CLOSED_RIM_RISE`; an unmeasured one says
#: nothing) costs this much.
TOP_MISMATCH_COST = 0.4
CLOSED_RIM_RISE = 0.10
#: ... and each box side's distance from the kind's typical size (the geometric middle of its
#: range), as a fraction of the range's half-width in log scale, times this (at most this per side):
#: of two candidates that both fit, the one of a typical size is taken (a 16 cm bowl over an 11 cm cup).
TYPICAL_SIZE_WEIGHT = 0.05
#: ... per box side (longest horizontal, shorter horizontal, height): the height counts twice as much
#: as each horizontal side, since it is measured about twice as well. The height runs from the
#: support plane to a top that both cameras see from above; the horizontal sides are a rectangle
#: around the points, widened by a neighbour's edge points that join the proposal and by sides one
#: camera alone sees. On the development scenes (sensor model, 2 distractors, seeds 0-29, every
#: proposal at least 90 % one object and holding 95 % of it) the median |log(measured / true)| is
#: 0.12 and 0.10 for the horizontal sides, 0.065 for the height (90th percentiles 0.32, 0.44 and
#: 0.27). Issue 14: a 23 cm bottle whose proposal held 4 % of a touching can (10.5 cm long, not 7)
#: lost "bottle" to the 12 cm can.
TYPICAL_SIDE_WEIGHTS = (0.5, 0.5, 1.0)
#: ... and, for a name of a kind with one side handle (:attr:`Kind.handles` 1: a cup, a kettle, a
#: pan) other than :data:`HANDLELESS_NAMES`, a candidate whose round body shows no side handle (a
#: side-handle share below :data:`HANDLE_SHARE`, :func:`dualgrasp.geometry.descriptors.side_handle`;
#: NaN, not round or not measured, says nothing) costs this much: a can and a mug have one size, and
#: only the mug has a handle.
HANDLE_MISSING_COST = 0.4
#: ... and one whose side handle could not be measured (NaN: a body that is not round, such as a
#: drill's grip or a box, or no support plane) costs half of it: a measured handle is evidence for
#: the kind, an unmeasured one is even odds between a handle and none. So of two fitting
#: candidates, one showing a handle wins over one that cannot show any (issue 14: a cup lost to a
#: drill's grip of a more typical cup size); an unmeasured one still wins over a round body without
#: a handle, and alone, or against other unmeasured ones, it is taken as before.
HANDLE_UNMEASURED_COST = 0.5 * HANDLE_MISSING_COST
#: A side handle is a part, not noise: at least this share of the round body's side points.
HANDLE_SHARE = 0.03
#: Names of a handled kind whose objects have no handle.
HANDLELESS_NAMES = frozenset({"glass", "tumbler", "beaker"})
#: ... and, for a name of a kind held by a pistol grip (:attr:`Kind.grip`: a drill), a candidate
#: whose side profile shows no grip under a body (its grip waist above :data:`GRIP_WAIST`,
#: :func:`dualgrasp.geometry.descriptors.grip_waist`; NaN says nothing) costs this much: a box or
#: a cup can have a drill's size, not its shape (issue 14).
GRIP_MISSING_COST = 0.4
#: A pistol grip is at most this share of the body's length along it: the grip is a hand's breadth
#: (3-6 cm fore and aft) and a drill's body reaches ahead of the hand to its chuck (12 cm at the
#: least, the prior's shortest), while a prism's profile (a box, a can, a cup) is about as long at
#: every level (about 1).
GRIP_WAIST = 0.5
#: ... and the reverse, for a name of an upright kind (:attr:`Kind.upright`: a bottle, a jar, a
#: can, a box), a candidate whose side profile narrows under its body to less than
#: :data:`GRIP_SHOWN` of the body's length costs :data:`GRIP_SHOWN_COST`: that is a body over a
#: pistol grip (a 3-4 cm grip under a body of 12 cm or more), which no object standing on its
#: whole base shows; a contoured bottle's waist keeps 0.7-0.9 of its shoulder, and a bottle's
#: neck is above its widest level, not under it. Issue 14: on pour seed 11 "bottle" went to a
#: drill (19 x 7 x 19 cm, grip waist 0.17) over the bottle's own proposal, whose box a few of
#: the drill's points had widened to 19 cm.
GRIP_SHOWN = 0.3
GRIP_SHOWN_COST = 0.4
#: A seat's board is 2-4 cm thick (a stool's, a chair's): a cell holding its edge reaches within
#: this of the seat's height (:func:`_seat_band`).
SEAT_THICKNESS = 0.02

_PHRASES: dict[tuple[str, ...], Kind] = {tuple(s.split()): k for k in KINDS for s in k.synonyms}
_VOCAB_WORDS = {w for phrase in _PHRASES for w in phrase}
_MAX_PHRASE = max(len(p) for p in _PHRASES)

#: Never objects to grasp (used by the fallback extraction).
_NON_GRASPABLE = {
    "table", "person", "people", "human", "robot", "me", "you", "him", "her", "them", "it", "floor", "counter",
    "countertop", "shelf", "water", "soup", "milk", "juice", "coffee", "tea", "wine", "liquid", "sauce", "oil",
    "hand", "hands", "arm", "arms", "gripper", "left", "right", "side", "top", "bottom", "end", "middle", "edge",
    "way", "hole", "nail", "screw", "sink", "room", "kitchen", "user", "operator",
}
#: Contents: listed only when nothing else is found.
_CONTENTS = {"vegetable", "vegetables", "fruit", "fruits", "food", "rice", "sugar", "salt", "crumbs", "crumb",
             "dust", "dirt", "cereal", "beans", "pasta", "carrot", "carrots", "pea", "peas", "ingredients"}
#: Parts of an object, not objects.
_PART_WORDS = {"cap", "handle", "knob", "neck", "spout", "grip", "trigger", "rim", "seat", "leg", "legs", "tine",
               "tines", "bristle", "bristles", "blade", "body", "base", "wall", "tip", "head", "cork", "lip"}
_DETERMINERS = {"the", "a", "an", "this", "that", "these", "those", "my", "your", "its", "our", "their", "his",
                "her", "some", "each", "every", "both", "one"}

_IRREGULAR_PLURALS = {"knives": "knife", "glasses": "glass", "dishes": "dish", "boxes": "box", "brushes": "brush",
                      "lids": "lid", "mice": "mouse", "people": "person"}


def _singular(word: str) -> str:
    """The singular of ``word`` when the vocabulary knows it (else ``word`` unchanged)."""
    if word in _VOCAB_WORDS:
        return word
    cands = []
    if word in _IRREGULAR_PLURALS:
        cands.append(_IRREGULAR_PLURALS[word])
    if word.endswith("ves"):
        cands += [word[:-3] + "fe", word[:-3] + "f"]
    if word.endswith("ies"):
        cands.append(word[:-3] + "y")
    if word.endswith("es"):
        cands.append(word[:-2])
    if word.endswith("s") and not word.endswith("ss"):
        cands.append(word[:-1])
    for c in cands:
        if c in _VOCAB_WORDS:
            return c
    return word


def _plain_singular(word: str) -> str:
    """A best-effort singular for words outside the vocabulary (fallback extraction)."""
    if word in _IRREGULAR_PLURALS:
        return _IRREGULAR_PLURALS[word]
    if len(word) > 4 and word.endswith("ies"):
        return word[:-3] + "y"
    if len(word) > 4 and word.endswith(("sses", "shes", "ches", "xes")):
        return word[:-2]
    if len(word) > 3 and word.endswith("s") and not word.endswith(("ss", "us", "is")):
        return word[:-1]
    return word


_TOKEN = re.compile(r"[a-z]+|[,;.!?:]")


def _tokens(text: str) -> list[str]:
    text = text.lower().replace("\u2019", "'")
    text = re.sub(r"'s\b", "", text)
    return _TOKEN.findall(text)


def _kind(name: str) -> Kind | None:
    words = [w for w in _tokens(name) if w.isalpha()]
    if not words:
        return None
    words[-1] = _singular(words[-1])
    for start in range(len(words)):  # the longest known tail: "red water bottle" -> "water bottle"
        k = _PHRASES.get(tuple(words[start:]))
        if k is not None:
            return k
    for w in reversed(words):  # any known word ("bottle of water")
        k = _PHRASES.get((_singular(w),))
        if k is not None:
            return k
    return None


def kind_of(name: str) -> str | None:
    """The kind (:data:`KINDS`) an object name refers to: ``"water bottle"`` -> ``"bottle"``; None if unknown."""
    k = _kind(name)
    return None if k is None else k.name


def _plain_name(name: str) -> str:
    """The head noun of a name, singular: ``"wine glasses"`` -> ``"glass"``."""
    words = [w for w in _tokens(name) if w.isalpha()]
    return _singular(words[-1]) if words else ""


# ----------------------------------------------------------------------------------------------
# Role words

_VERB_CLASSES: dict[str, set[str]] = {
    "pour": {"pour", "empty", "tip", "decant", "drain", "dispense"},
    "fill": {"fill", "refill"},
    "open": {"open", "unscrew", "uncap", "uncork", "uncover", "unlid", "twist", "screw", "close", "recap", "seal",
             "tighten", "loosen", "cover"},
    "hold": {"hold", "steady", "keep", "stabilise", "stabilize", "support", "secure", "brace", "immobilise",
             "immobilize"},
    "active": {"stir", "sweep", "drill", "cut", "slice", "chop", "write", "draw", "hammer", "scoop", "wipe", "brush",
               "scrub", "mix", "whisk", "spread", "ladle", "serve", "shake", "spray", "clean", "dust", "mash",
               "flip", "beat", "paint", "poke", "saw", "knock", "stab"},
    "transport": {"pick", "lift", "carry", "move", "raise", "bring", "take", "grab", "grasp", "get", "fetch", "put",
                  "place", "set", "transfer", "push", "pull", "slide", "remove", "lower", "drop", "collect",
                  "hoist", "return"},
    "handover": {"hand", "give", "pass", "deliver", "offer", "present"},
    "use": {"use", "employ", "wield"},
}
_VERB_OF = {v: c for c, vs in _VERB_CLASSES.items() for v in vs}
_IRREGULAR_VERBS = {"held": "hold", "kept": "keep", "took": "take", "taken": "take", "brought": "bring",
                    "gave": "give", "given": "give", "swept": "sweep", "got": "get", "wrote": "write",
                    "written": "write", "drawn": "draw", "shook": "shake", "beaten": "beat"}
_BOUNDARY = {",", ";", ".", "!", "?", ":", "while", "whilst", "then", "before", "after", "so", "as", "until",
             "once", "when"}
_INSTRUMENT_PREPS = {"with", "using"}
_PLACE_PREPS = {"into", "in", "onto", "on", "inside", "to", "toward", "towards", "over", "at", "beside", "next",
                "near", "under", "above", "below", "off", "onto", "behind", "across"}
#: After these a noun that is also a verb is read as the verb ("..., then brush the table").
_CLAUSE_START = {",", ";", ".", "!", "?", ":", "then", "please", "now", "first", "next", "also", "and", "to",
                 "you", "robot", "while"}
_OBJECT_FOLLOWERS = _DETERMINERS | {"it", "them", "up", "off", "over", "down", "out", "away", "me", "him", "her",
                                     "all", "round", "around"}
_OPENING_PARTS = {"cap", "lid", "cork", "top", "cover", "stopper"}
_REMOVING = {"take", "remove", "pull", "lift", "twist", "get", "taking", "removing", "pulling", "lifting"}


#: Words with no meaning of their own for the rules (they only join or quantify).
_FUNCTION_WORDS = {"and", "or", "of", "for", "by", "from", "out", "up", "down", "away", "please", "now", "first",
                   "also", "it", "them", "me", "you", "all", "round", "around", "back", "again", "too", "very",
                   "is", "are", "be", "can", "could", "would", "will", "do", "then", "there", "here", "into",
                   "carefully", "gently", "slowly", "quickly", "together", "hands", "hand", "both", "other"}


def unknown_words(task: str) -> list[str]:
    """The words of ``task`` the rules reasoner has no meaning for, in order, once each: not a
    vocabulary noun (:data:`KINDS`), not a verb of its lexicon, not a part, content or function word.
    Colours and other adjectives land here too: the rules do not read them."""
    known = (_DETERMINERS | _INSTRUMENT_PREPS | _PLACE_PREPS | _BOUNDARY | _CLAUSE_START | _NON_GRASPABLE
             | _CONTENTS | _PART_WORDS | _FUNCTION_WORDS | _OPENING_PARTS | _REMOVING)
    out: list[str] = []
    for t in _tokens(task):
        if not t.isalpha() or t in known or _singular(t) in _VOCAB_WORDS or _plain_singular(t) in _VOCAB_WORDS \
                or _verb_class(t) is not None or t in _IRREGULAR_PLURALS or t in out:
            continue
        out.append(t)
    return out


def _verb_class(word: str) -> str | None:
    if word in _VERB_OF:
        return _VERB_OF[word]
    if word in _IRREGULAR_VERBS:
        return _VERB_OF.get(_IRREGULAR_VERBS[word])
    cands = []
    if word.endswith("ing") and len(word) > 5:
        stem = word[:-3]
        cands += [stem, stem + "e", stem[:-1] if len(stem) > 2 and stem[-1] == stem[-2] else stem]
    if word.endswith("ed") and len(word) > 4:
        stem = word[:-2]
        cands += [stem, word[:-1], stem[:-1] if len(stem) > 2 and stem[-1] == stem[-2] else stem]
    if word.endswith("es") and len(word) > 4:
        cands.append(word[:-2])
    if word.endswith("s") and len(word) > 3:
        cands.append(word[:-1])
    for c in cands:
        if c in _VERB_OF:
            return _VERB_OF[c]
    return None


@dataclass(frozen=True)
class _Mention:
    start: int
    end: int  # token span [start, end)
    name: str
    kind: Kind | None


def _is_verb_slot(tokens: list[str], i: int) -> bool:
    """Whether the noun-or-verb word at ``i`` is used as a verb ("Brush the table", "Can you...")."""
    w = tokens[i]
    prev = tokens[i - 1] if i > 0 else None
    nxt = tokens[i + 1] if i + 1 < len(tokens) else None
    if w == "can" and nxt in ("you", "i", "we", "it", "the"):
        return prev is None or prev in _CLAUSE_START
    if _verb_class(w) is None:
        return False
    if prev is None or prev in (_CLAUSE_START - {"and", "to"}):
        return True
    if prev in ("and", "to"):
        return nxt is None or nxt in _OBJECT_FOLLOWERS
    return False


def _find_mentions(tokens: list[str]) -> list[_Mention]:
    out: list[_Mention] = []
    i = 0
    while i < len(tokens):
        hit = None
        for n in range(min(_MAX_PHRASE, len(tokens) - i), 0, -1):
            words = tokens[i:i + n]
            if not all(w.isalpha() for w in words):
                continue
            key = tuple(words[:-1]) + (_singular(words[-1]),)
            kind = _PHRASES.get(key)
            if kind is not None:
                hit = (n, key, kind)
                break
        if hit is not None and not (hit[0] == 1 and _is_verb_slot(tokens, i)):
            n, key, kind = hit
            out.append(_Mention(i, i + n, " ".join(key), kind))
            i += n
            continue
        i += 1
    return out


@dataclass(frozen=True)
class _Context:
    relation: str | None  # instrument | source | place | None
    verb_class: str | None
    verb: str | None


def _context(tokens: list[str], mentions: list[_Mention], m: _Mention) -> _Context:
    """The preposition introducing mention ``m`` and the nearest verb before it, in its clause."""
    at = {k: mm for mm in mentions for k in range(mm.start, mm.end)}
    relation = None
    j = m.start - 1
    while j >= 0:
        t = tokens[j]
        if t in _BOUNDARY:
            break
        if j in at:  # another object: skip it ("pour from the bottle into the cup")
            j = at[j].start - 1
            continue
        if relation is None:
            if t in _INSTRUMENT_PREPS:
                relation = "instrument"
            elif t == "from" or (t == "of" and j > 0 and tokens[j - 1] == "out"):
                relation = "source"
            elif t in _PLACE_PREPS:
                relation = "place"
        vc = _verb_class(t)
        if vc is not None:
            return _Context(relation, vc, t)
        j -= 1
    return _Context(relation, None, None)


def _explicit_arms(tokens: list[str], mentions: list[_Mention]) -> dict[int, str]:
    """Explicit hands in the sentence: {mention index: left | right | bimanual | one}."""
    found: list[tuple[int, str]] = []
    hands = {"hand", "hands", "arm", "arms", "gripper", "grippers"}
    for i, t in enumerate(tokens):
        nxt = tokens[i + 1] if i + 1 < len(tokens) else None
        if t in ("left", "right") and nxt in hands:
            found.append((i, t))
        elif t in ("both", "two") and nxt in hands:
            found.append((i, "bimanual"))
        elif t in ("bimanually", "bimanual"):
            found.append((i, "bimanual"))
        elif t in ("one", "single") and nxt in ("hand", "arm", "gripper"):
            found.append((i, "one"))
    out: dict[int, str] = {}
    for pos, arm in found:
        before = [k for k, m in enumerate(mentions) if m.end <= pos and not any(
            tokens[q] in _BOUNDARY for q in range(m.end, pos))]
        after = [k for k, m in enumerate(mentions) if m.start > pos and not any(
            tokens[q] in _BOUNDARY for q in range(pos, m.start))]
        if before:
            out.setdefault(before[-1], arm)
        elif after:
            out.setdefault(after[0], arm)
    return out


def _match_mention(name: str, mentions: list[_Mention]) -> int | None:
    """Which mention an object name refers to: same phrase, same head noun, or same kind."""
    name = " ".join(_singular(w) if k == len(name.split()) - 1 else w for k, w in enumerate(name.lower().split()))
    for k, m in enumerate(mentions):
        if m.name == name:
            return k
    head = name.split()[-1] if name.split() else name
    for k, m in enumerate(mentions):
        if m.name.split()[-1] == head:
            return k
    kind = _kind(name)
    if kind is not None:
        for k, m in enumerate(mentions):
            if m.kind is kind:
                return k
    return None


@dataclass(frozen=True)
class _Parsed:
    tokens: list[str]
    mentions: list[_Mention]
    explicit: dict[int, str]

    @property
    def verb_classes(self) -> set[str]:
        return {c for t in self.tokens if (c := _verb_class(t)) is not None}


def _parse(task: str) -> _Parsed:
    tokens = _tokens(task)
    mentions = _find_mentions(tokens)
    return _Parsed(tokens, mentions, _explicit_arms(tokens, mentions))


def _opening(parsed: _Parsed, kind: Kind | None) -> bool:
    """The task opens or closes an object of this kind (needs one hand to hold it, one to turn/lift)."""
    if kind is None or not kind.openable:
        return False
    if "open" in parsed.verb_classes:
        return True
    # "take the cap off the bottle", "remove the lid of the jar" (not "pick it up by its cap")
    toks = parsed.tokens
    return any(t in _REMOVING and any(w in _OPENING_PARTS for w in toks[i + 1:i + 4]) for i, t in enumerate(toks))


# ----------------------------------------------------------------------------------------------
# Cell geometry


class _Cells:
    """The populated cells of one request as arrays, with the object-level references."""

    def __init__(self, req: CellRequest):
        self.req = req
        pop = [i for i, c in enumerate(req.cells)
               if c.num_points > 0 and np.all(np.isfinite(np.asarray(c.center, dtype=float)))]
        self.index = np.array(pop, dtype=int)
        cells = [req.cells[i] for i in pop]
        self.labels = [c.label for c in cells]
        self.n = np.array([c.num_points for c in cells], dtype=float)
        self.c = np.array([np.asarray(c.center, dtype=float) for c in cells]).reshape(-1, 3)
        f = lambda v: float(v) if np.isfinite(v) else 0.0  # noqa: E731
        self.top = np.array([f(c.top_height) for c in cells])
        self.bottom = np.array([f(c.bottom_height) for c in cells])
        self.radial = np.array([f(c.radial) for c in cells])
        self.thick = np.array([f(c.thickness) for c in cells])
        self.across = np.array([float(c.across) for c in cells])  # NaN where unknown
        self.count = len(cells)
        if not self.count:
            return
        self.nmax = float(self.n.max())
        self.solid = self.n >= 0.1 * self.nmax
        self.H = max(float(self.top.max()), 1e-3)
        self.rmax = max(float(self.radial[self.solid].max()), 1e-3)
        self.tref = max(float(np.percentile(self.thick[self.solid], 75)), 1e-3)
        self.tmax = max(float(self.thick[self.solid].max()), 1e-3)
        self.yc = float(np.asarray(req.obj.center, dtype=float)[1])
        y = self.c[:, 1]
        self.yspan = max(float(y.max() - y.min()) / 2, 1e-3)
        self.mid = (self.top + self.bottom) / 2 / self.H
        # Mean height above the support plane (the object's box reaches down to it).
        floor = float(np.asarray(req.obj.center, dtype=float)[2] - np.asarray(req.obj.extent, dtype=float)[2] / 2)
        self.zmean = self.c[:, 2] - floor

    def protrusions(self) -> np.ndarray:
        """Thin protrusions (handles): well populated, thin, further from the axis than the body's
        cells (a cell with few points, or a silhouette strip of a round body, is thin too), and near
        the object's long axis: a side handle sticks out at an end of it (it is what makes that side
        the longest), while the corners of a rectangular body, as far and as thin, lie off it. And
        it reaches the object's upper half: a side handle is fixed at or near the rim (a pot's, a
        pan's, a tray's, a cup's from its middle up), so a protrusion whose points all lie in the
        lower half is a foot or something standing against the body (issue 14, development open
        pot 16: a drill's battery beside the pot, 0-6 cm high on a 16 cm pot, was the pot's
        handle)."""
        body_radius = float(np.median(self.radial[self.solid]))
        far = self.radial >= max(0.6 * self.rmax, 1.15 * body_radius)  # beyond the body's silhouette
        half_width = float(np.asarray(self.req.obj.extent, dtype=float)[1]) / 2
        on_axis = ~(self.across > HANDLE_AXIS_FRACTION * half_width)  # NaN (unknown): not excluded
        # A handle fills a small cell only partly: 5 % of the fullest cell's points suffice.
        upper = self.top >= HANDLE_TOP_FRACTION * self.H
        return (self.n >= 0.05 * self.nmax) & far & (self.thick <= 0.6 * self.tref) & on_axis & upper


@dataclass
class _Choice:
    score: np.ndarray  # per populated cell, higher is better
    allowed: np.ndarray  # bool per populated cell
    rule: str
    # bool per populated cell, or None: what the filters never relax while any cell meets it, not
    # even for the planner's feedback (the hand holding a pot must not take the knob the other lifts)
    required: np.ndarray | None = None
    # (allowed, score) per populated cell, or None: where the rule lets the hand go instead when the
    # planner says no grasp in its cells holds the object (feedback "... do not hold ..."), and in
    # which order; None: nowhere else (the task needs that part: a cap, a lid's knob)
    alternative: tuple[np.ndarray, np.ndarray] | None = None


def _pick(cs: _Cells, choice: _Choice, exclude: set[str], prefer: set[str] | None = None) -> int:
    """Index (into the populated cells) of the best allowed cell; relaxes the filters when needed.
    ``prefer`` (cells the feedback says have reachable grasps) narrows every filter first."""
    order = np.lexsort((np.arange(cs.count), -cs.n, -choice.score))  # best score, then fuller, then label order
    not_excl = np.array([lab not in exclude for lab in cs.labels])
    masks = [choice.allowed & not_excl, cs.solid & not_excl, not_excl, choice.allowed, np.ones(cs.count, bool)]
    if prefer:
        offered = np.array([lab in prefer for lab in cs.labels])
        masks = [m & offered for m in masks[:3]] + masks
    if choice.required is not None:
        masks = [m & choice.required for m in masks] + masks
    for mask in masks:
        for k in order:
            if mask[k]:
                return int(k)
    raise ReasonerError("no cell covers the object")  # pragma: no cover - count > 0 is checked first


def _rule_top(cs: _Cells) -> _Choice:
    score = cs.top / cs.H - 0.5 * cs.radial / cs.rmax + 0.05 * cs.n / cs.nmax
    return _Choice(score, cs.n >= 0.05 * cs.nmax, "top part (cap/knob): highest cell top near the axis")


def _top_only(cs: _Cells) -> np.ndarray:
    """Cells that are only the object's top: the neck or cap of a bottle, the rim over a cup's opening."""
    return (cs.top / cs.H > 0.9) & (cs.bottom / cs.H > 0.5)


def _rule_body(cs: _Cells, sign: float = 0.0) -> _Choice:
    top_only = _top_only(cs)
    score = (cs.n / cs.nmax + 0.5 * cs.thick / cs.tmax - 2.0 * np.abs(cs.mid - 0.4) - 1.0 * top_only
             + 0.1 * sign * (cs.c[:, 1] - cs.yc) / cs.yspan)
    allowed = cs.solid & ~top_only
    # Where the body's grasps do not hold: another body cell, never the top alone.
    return _Choice(score, allowed, "body: populated, wide cell at mid-height, not the neck or cap",
                   alternative=(allowed, score))


def _rule_centre(cs: _Cells) -> _Choice:
    score = cs.n / cs.nmax - cs.radial / cs.rmax
    return _Choice(score, cs.solid, "most populated cell nearest the object's axis")


def _rule_side(cs: _Cells, sign: float, high_only: bool = False) -> _Choice:
    """The populated cell furthest to the hand's side (sign +1: +y, the left hand)."""
    side = sign * (cs.c[:, 1] - cs.yc) / cs.yspan
    allowed = cs.solid.copy()
    if high_only:
        allowed &= _seat_band(cs)[0]
        if not allowed.any():
            allowed = cs.solid.copy()
    score = side + 0.1 * cs.n / cs.nmax
    where = "left (+y)" if sign > 0 else "right (-y)"
    return _Choice(score, allowed, f"the {where} extreme of the object" + (" at its top (seat)" if high_only else ""))


def _has_knob(cs: _Cells) -> bool:
    """A lid with a knob on top: the highest cell is nearer the axis than the median cell and stands
    above the typical cell top by more than 5 % of the object's radius (half its shorter horizontal
    side): a small protrusion over the lid's middle. A pot alone has a flat top (its rim)."""
    k = int(np.argmax(np.where(cs.solid, cs.top, -np.inf)))
    radius = max(float(np.asarray(cs.req.obj.extent, dtype=float)[1]) / 2, 1e-3)
    return bool(cs.radial[k] <= np.median(cs.radial[cs.solid])
                and cs.top[k] - np.median(cs.top[cs.solid]) > 0.05 * radius)


def _lid_cells(cs: _Cells) -> tuple[np.ndarray, np.ndarray]:
    """``(only_top, crowded)``: cells that are only the top of the object (reaching the top 20 %
    of the height, not the lower 35 %: a lid on a pot, its rim) and, when a knob shows a lid on
    top, cells whose points crowd at their top (mean height past 65 % of the cell's span: mostly
    lid, a little body). Thin protrusions are neither."""
    prot = cs.protrusions()
    only_top = (cs.top >= 0.8 * cs.H) & (cs.bottom > 0.35 * cs.H) & ~prot
    crowded = np.zeros(cs.count, bool)
    if _has_knob(cs):
        crowd = (cs.zmean - cs.bottom) / np.maximum(cs.top - cs.bottom, 1e-3)
        crowded = (cs.top >= 0.7 * cs.H) & (crowd > 0.65) & ~only_top & ~prot
    return only_top, crowded


def _rule_handle(cs: _Cells, sign: float, fallback: str, under_lid: bool = False) -> _Choice:
    """A thin protrusion (handle), on the hand's side; else ``fallback`` (body | side). With
    ``under_lid`` (holding a pot whose lid comes off) never a cell that is only the object's top
    nor mostly its lid (:func:`_lid_cells`), and, however the filters relax, never the lid's middle:
    an only-top cell near the axis, the knob the other hand lifts (:attr:`_Choice.required`; an
    only-top cell at the rim may still hold the pot's wall under the lid's edge)."""
    if under_lid:
        only_top, crowded = _lid_cells(cs)
        keep = ~(only_top | crowded)
        required = ~(only_top & (cs.radial <= 0.5 * cs.rmax))
    else:
        keep, required = np.ones(cs.count, bool), None
    prot = cs.protrusions() & keep
    side = sign * (cs.c[:, 1] - cs.yc) / cs.yspan
    if sign:
        prot &= side > 0  # a two-handled object: only the handle on the hand's own side
    score = cs.radial / cs.rmax - cs.thick / cs.tref + 0.5 * side + 0.1 * cs.n / cs.nmax
    # A one-handled vessel (a cup, a kettle) may be held by its handle or its body, never by its
    # top alone (the opening): where the chosen cells' grasps do not hold, the farthest and
    # thinnest of the other cells first (a handle the protrusion test missed, then the body).
    alternative = ((cs.n >= 0.05 * cs.nmax) & ~_top_only(cs), score) if fallback == "body" else None
    if prot.any():
        return _Choice(score, prot, "handle: a thin protrusion far from the axis" +
                       (" on the hand's side" if sign else ""), required=required, alternative=alternative)
    if fallback == "body":
        ch = _rule_body(cs, sign)
        return _Choice(ch.score, ch.allowed, "no handle visible; " + ch.rule, alternative=alternative)
    ch = _rule_side(cs, sign or 1.0)
    score = ch.score
    if under_lid:
        # When the filters relax (feedback: grasps only elsewhere), a cell that is mostly lid
        # still beats one that is only lid (the knob the other hand lifts).
        score = score - 2.0 * only_top - 1.0 * crowded
        # No handle was seen, so the side's cell is a guess at where the pot can be held. When the
        # planner says no grasp there holds it and names the cells where reachable grasps that hold
        # are, any of those but the lid's middle (``required``) holds the pot: the hand's own side
        # first (the far side puts the arm across the object, into the other arm's way). The
        # only-top test is not applied there: a handle seen from beyond the pot shares its cell
        # with the lid's rim, and the cell reads as lid (its points span from the handle up to the
        # lid's top), while the planner's grasps there hold the handle.
        return _Choice(score, ch.allowed & keep, "no thin handle; " + ch.rule + ", below the lid",
                       required=required, alternative=(cs.n >= 0.05 * cs.nmax, ch.score))
    return _Choice(score, ch.allowed & keep, "no thin handle; " + ch.rule, required=required)


def _rule_wall(cs: _Cells, sign: float) -> _Choice:
    side = sign * (cs.c[:, 1] - cs.yc) / cs.yspan
    score = side + 0.5 * cs.radial / cs.rmax + 0.2 * cs.n / cs.nmax
    # The wall is the footprint's outer ring (as for a handle, beyond 0.6 of the largest radial
    # distance): a high cell nearer the axis is the inside, or what lies in it (vegetables in a bowl
    # reach its rim's height).
    return _Choice(score, cs.solid & (cs.top >= 0.6 * cs.H) & (cs.radial >= 0.6 * cs.rmax),
                   "wall/rim on the hand's side")


def _long_axis(cs: _Cells) -> np.ndarray:
    """Each cell centre's coordinate along the object's main horizontal axis (the principal axis of
    the solid cells' centres, weighted by their points)."""
    xy = cs.c[:, :2]
    w = cs.n * cs.solid
    mean = (xy * w[:, None]).sum(0) / max(w.sum(), 1e-9)
    d = xy - mean
    cov = (d * w[:, None]).T @ d / max(w.sum(), 1e-9)
    return d @ np.linalg.eigh(cov)[1][:, -1]


#: Heights at which the layer profiles of :func:`_extent_profile` are taken (fractions of H).
_LEVELS = (np.arange(24) + 0.5) / 24


def _extent_profile(cs: _Cells) -> tuple[np.ndarray, np.ndarray]:
    """``(levels, extent)``: at each height, how far the solid cells that reach it (bottom <= z <=
    top) spread along the main horizontal axis, metres."""
    s = _long_axis(cs)
    z = _LEVELS * cs.H
    cover = cs.solid[None, :] & (cs.bottom[None, :] <= z[:, None]) & (cs.top[None, :] >= z[:, None])
    ext = np.array([float(s[c].max() - s[c].min()) if c.any() else 0.0 for c in cover])
    return z, ext


def _drill_layers(cs: _Cells) -> tuple[float, float, float]:
    """``(grip_bottom, grip_top, body_bottom)`` heights of a pistol-grip drill, from its layers: the
    body is the longest horizontal mass at the top (the highest run of heights whose extent along
    the main axis is at least 60 % of the longest); the grip is the waist below it (the heights
    below the body where the extent is least, within a quarter of the range); below the grip any
    wider base (a battery) or nothing."""
    z, ext = _extent_profile(cs)
    emax = float(ext.max())
    wide = ext >= 0.6 * emax
    k = int(np.flatnonzero(wide).max())  # the top of the body band
    while k > 0 and wide[k - 1]:
        k -= 1
    body_bottom = float(z[k])
    below = np.arange(k)
    if not len(below):  # nothing visible below the body
        return 0.0, body_bottom, body_bottom
    emin = float(ext[below].min())
    waist = below[ext[below] <= emin + 0.25 * (emax - emin)]
    j = int(waist[np.argmin(np.abs(waist - waist.mean()))])  # the contiguous waist run around its middle
    lo = hi = j
    while lo - 1 in set(waist.tolist()):
        lo -= 1
    while hi + 1 in set(waist.tolist()):
        hi += 1
    step = cs.H / len(_LEVELS)
    return float(z[lo] - step / 2), float(min(z[hi] + step / 2, body_bottom)), body_bottom


def _rule_drill(cs: _Cells) -> _Choice:
    g_lo, g_hi, body_bottom = _drill_layers(cs)
    g_mid = (g_lo + g_hi) / 2 / cs.H
    body_only = cs.bottom >= body_bottom  # every point of the cell in the body's band
    base_only = cs.top <= g_lo  # every point below the grip (a battery)
    score = (-4.0 * np.abs(cs.mid - g_mid) - 1.0 * cs.thick / cs.tmax - 1.0 * body_only - 0.5 * base_only
             + 1.0 * cs.n / cs.nmax)
    allowed = cs.solid & ~body_only
    return _Choice(score, allowed if allowed.any() else cs.solid,
                   f"drill grip: the thin part under the body (the waist at {100 * g_lo:.0f}-{100 * g_hi:.0f} cm, "
                   f"the body from {100 * body_bottom:.0f} cm up), above any base")


def _seat_band(cs: _Cells) -> tuple[np.ndarray, float]:
    """``(cells, height)``: the seat of a stool or chair is its widest horizontal layer, the one that
    gathers most points: the cells whose mean point height lies within H/8 of a height gather the
    most points around the seat's height (their weighted mean); the seat's cells are those whose
    points reach that layer (a chair's back above it and the legs below it do not gather as many)
    and whose highest point reaches the seat's top (within :data:`SEAT_THICKNESS`): the hands take
    the seat by its edge, whose side runs down from the top surface by the board's thickness, so a
    cell whose points all lie lower is a leg, a rail, or something standing against the seat (a
    bottle beside a stool shares its proposal: issue 14, development stool seeds 17 and 18, the
    hand on the bottle's body 2.6 cm and more under the seat's top)."""
    w = cs.H / 8
    z = cs.zmean
    cand = np.flatnonzero(cs.solid)
    mass = np.array([cs.n[cs.solid & (np.abs(z - z[i]) <= w)].sum() for i in cand])
    best = cand[mass >= mass.max() - 1e-9]
    i = int(best[np.argmax(z[best])])  # a tie: the higher layer
    near = cs.solid & (np.abs(z - z[i]) <= w)
    z_s = float((z[near] * cs.n[near]).sum() / cs.n[near].sum())
    return cs.solid & (cs.top >= z_s - min(w, SEAT_THICKNESS)) & (cs.bottom <= z_s + w), z_s


def _rule_tool_end(cs: _Cells, kind: Kind) -> _Choice:
    """The handle end of a tool lying on the table (fork, broom...). Cells that stand taller than
    the tallest object of the kind (its size prior's height) hold a neighbour merged into the
    proposal, not the tool, and do not count in its ends (issue 14, development stir 51: a cup's
    side, 6 cm high, at one end of a fork's proposal made that end the "higher" one, the handle's,
    and the hand took the cup's handle)."""
    solid = cs.solid
    own = solid & (cs.top <= kind.prior[2][1])
    if own.sum() >= 2:
        solid = own
    if solid.sum() < 2:
        ch = _rule_centre(cs)
        return _Choice(ch.score, ch.allowed, "one cell on the tool: " + ch.rule)
    s = _long_axis(cs)
    smin, smax = float(s[solid].min()), float(s[solid].max())
    L = smax - smin
    if L < 0.03:
        ch = _rule_centre(cs)
        return _Choice(ch.score, ch.allowed, "tool ends not separable: " + ch.rule)
    ends = [solid & (s <= smin + L / 3), solid & (s >= smax - L / 3)]

    def feat(mask):
        ww = cs.n[mask]
        return (float((cs.thick[mask] * ww).sum() / ww.sum()), float(cs.top[mask].max()), float(cs.bottom[mask].min()))

    (ta, topa, bota), (tb, topb, botb) = feat(ends[0]), feat(ends[1])
    width = (ta - tb) / max(ta, tb, 1e-3)  # > 0: end A is wider
    if kind.handle_end == "thick":
        width = -width  # a screwdriver's handle is its thick end
    if kind.flat_head:
        height = (topb - topa) / cs.H  # > 0: end A is flatter
    else:
        height = (topa - topb) / cs.H + (botb - bota) / cs.H  # > 0: end A is taller or on the table
    work = width + height  # > 0: the working end is A
    handle, working_at = (1, smin) if work > 0 else (0, smax)
    dist = np.abs(s - working_at) / L
    score = cs.n / cs.nmax + 0.5 * dist
    what = {"thin": "thinner", "thick": "thicker"}.get(kind.handle_end or "thin", "thinner")
    return _Choice(score, ends[handle],
                   f"tool handle end: the {what}{' and higher' if kind.flat_head else ''} end of the long axis, "
                   f"away from the working end (end widths {ta:.3f}/{tb:.3f} m, tops {topa:.3f}/{topb:.3f} m)")


def _paper_pair(cs: _Cells) -> tuple[int, int, str]:
    """The two solid cells most separated along the longest horizontal direction (left: larger y)."""
    cand = np.flatnonzero(cs.solid)
    if len(cand) < 2:
        cand = np.arange(cs.count)
    xy = cs.c[cand, :2]
    d = xy - xy.mean(0)
    if len(cand) > 1 and np.linalg.norm(d) > 1e-9:
        u = np.linalg.eigh(d.T @ d)[1][:, -1]
    else:
        u = np.array([0.0, 1.0])
    s = d @ u
    best, pair = -1.0, (int(cand[0]), int(cand[-1]))
    for a in range(len(cand)):
        for b in range(a + 1, len(cand)):
            sep = abs(s[a] - s[b]) + 1e-6 * (cs.n[cand[a]] + cs.n[cand[b]]) / cs.nmax
            if sep > best + 1e-12:
                best, pair = sep, (int(cand[a]), int(cand[b]))
    i, j = pair
    left, right = (i, j) if cs.c[i, 1] >= cs.c[j, 1] else (j, i)
    return left, right, f"paper: two cells on opposite sides for balance ({best:.3f} m apart along the long axis)"


_FEEDBACK_CELLS = re.compile(r"cells?(?:\(s\))?\s*[\[(]?\s*((?:[\"']?\d+[\"']?(?:\s*,\s*|\s+and\s+|\s+or\s+)?)+)",
                             re.I)
_FEEDBACK_HAND = re.compile(r"\b(left|right)\s+(?:hand|arm|gripper)", re.I)
_FEEDBACK_OFFER = re.compile(r"\bgrasps?\s+(?:exists?|are|is|found)\b|\bcan\s+be\s+grasped\b", re.I)
#: A clause saying the grasps in the cells it names do not hold the object (they exist but slip).
_FEEDBACK_WEAK = re.compile(r"\bdo(?:es)?\s+not\s+hold\b|\bwould\s+slip\b", re.I)
#: A clause asking for other cells only where the task allows (the planner has a pair, a weaker one).
_FEEDBACK_OPTIONAL = re.compile(r"\bif\s+the\s+task\s+allows\b", re.I)


def _feedback_cells(req: CellRequest) -> tuple[dict[str, set[str]], dict[str, set[str]]]:
    """Cells the feedback says could not be used, and cells it says have reachable grasps, per
    hand: ``({"left": {...}, "right": {...}}, {"left": {...}, "right": {...}})``.

    Each clause ("...; ...") naming cells ("cell 5", "cells 3 and 4", "cell(s) ['3']") excludes
    them for the hand it names ("for the left hand"), or for both when it names none; a clause
    saying grasps exist there ("reachable grasps exist in cell(s) ['8', '24']") offers them instead.
    """
    out: dict[str, set[str]] = {"left": set(), "right": set()}
    offered: dict[str, set[str]] = {"left": set(), "right": set()}
    if not req.feedback:
        return out, offered
    valid = set(req.labels)
    for clause in re.split(r"[;.]", req.feedback):
        cells: set[str] = set()
        for m in _FEEDBACK_CELLS.finditer(clause):
            cells |= set(re.findall(r"\d+", m.group(1)))
        cells &= valid
        if not cells:
            continue
        hands = {h.lower() for h in _FEEDBACK_HAND.findall(clause)} or {"left", "right"}
        target = offered if _FEEDBACK_OFFER.search(clause) else out
        for h in hands:
            target[h] |= cells
    return out, offered


def _weak_hands(req: CellRequest) -> set[str]:
    """The hands for which the feedback says the grasps in the cells named do not hold the object
    (the hand it names in that clause, both when it names none)."""
    out: set[str] = set()
    for clause in re.split(r"[;.]", req.feedback or ""):
        if _FEEDBACK_WEAK.search(clause) and _FEEDBACK_CELLS.search(clause):
            out |= {h.lower() for h in _FEEDBACK_HAND.findall(clause)} or {"left", "right"}
    return out


def _optional_hands(req: CellRequest) -> set[str]:
    """The hands the feedback asks to move only if the task allows (the hand its clause names,
    both when it names none)."""
    out: set[str] = set()
    for clause in re.split(r"[;.]", req.feedback or ""):
        if _FEEDBACK_OPTIONAL.search(clause):
            out |= {h.lower() for h in _FEEDBACK_HAND.findall(clause)} or {"left", "right"}
    return out


def _pick_offered(cs: _Cells, choice: _Choice, allowed: np.ndarray, score: np.ndarray, exclude: set[str],
                  prefer: set[str]) -> tuple[int, bool]:
    """``(index, moved)``: the best of the ``allowed`` cells by ``score`` (and ``choice.required``
    when set), among the offered ones when the feedback offers some, never an excluded one; else
    the rule's own choice without the feedback (``moved`` False)."""
    mask = allowed & np.array([lab not in exclude and (not prefer or lab in prefer) for lab in cs.labels])
    if choice.required is not None:
        mask &= choice.required
    for k in np.lexsort((np.arange(cs.count), -cs.n, -score)):
        if mask[k]:
            return int(k), True
    return _pick(cs, choice, set()), False


def _pick_allowed(cs: _Cells, choice: _Choice, exclude: set[str], prefer: set[str]) -> tuple[int, bool]:
    """``(index, moved)``: the best offered cell the rule itself allows (``choice.allowed``, and
    ``choice.required`` when set), never an excluded one; else the rule's own choice without the
    feedback (``moved`` False: no offered cell is the part the task needs)."""
    return _pick_offered(cs, choice, choice.allowed, choice.score, exclude, prefer)


def _pick_alternative(cs: _Cells, choice: _Choice, exclude: set[str], prefer: set[str]) -> tuple[int, bool]:
    """``(index, moved)``: the best cell the rule accepts instead of its own (``choice.alternative``),
    among the offered cells when the feedback offers some, never an excluded one; else the rule's own
    choice without the feedback (``moved`` False: nothing better for the task)."""
    if choice.alternative is None:
        return _pick(cs, choice, set()), False
    return _pick_offered(cs, choice, *choice.alternative, exclude, prefer)


def _excluded(req: CellRequest) -> dict[str, set[str]]:
    """Cells the feedback says could not be used, per hand (see :func:`_feedback_cells`)."""
    return _feedback_cells(req)[0]


# ----------------------------------------------------------------------------------------------
# The reasoner


def _summary(o: ObjectSummary) -> dict:
    return {"name": o.name, "proposal": int(o.proposal),
            "center": [round(float(v), 4) for v in np.asarray(o.center, dtype=float)],
            "extent": [round(float(v), 4) for v in np.asarray(o.extent, dtype=float)],
            **({"rim_rise": round(float(o.rim_rise), 3)} if math.isfinite(o.rim_rise) else {}),
            **({"handle_share": round(float(o.handle_share), 3)} if math.isfinite(o.handle_share) else {}),
            **({"grip_waist": round(float(o.grip_waist), 3)} if math.isfinite(o.grip_waist) else {})}


def _side_of(o: ObjectSummary) -> str:
    y = float(np.asarray(o.center, dtype=float)[1])
    return "left" if y > 0 else "right"


class RulesReasoner:
    """The offline rule-based reasoner (see the module docstring for every rule).

    Attributes:
        name: ``"rules"``.
        transcript: Every exchange: ``step``, ``object``, ``request``, ``response`` (the rules that
            fired), ``parsed`` (the answer), ``attempt``, ``seconds``, ``error``.
    """

    name = "rules"

    def __init__(self) -> None:
        self.transcript = Transcript()

    # -- bookkeeping -------------------------------------------------------------------------

    def _record(self, step: str, obj: str | None, request: dict, response: str, parsed, t0: float,
                error: str | None = None) -> None:
        self.transcript.add(step=step, object=obj, request=request, response=response,
                            parsed=None if parsed is None else parsed.model_dump(), attempt=1,
                            seconds=round(time.perf_counter() - t0, 6), error=error)

    def _fail(self, step: str, obj: str | None, request: dict, problem: str, t0: float):
        self._record(step, obj, request, "", None, t0, error=problem)
        raise ReasonerError(f"rules reasoner, {step}: {problem}")

    # -- extraction ----------------------------------------------------------------------------

    def extract_objects(self, task: str) -> ObjectsAnswer:
        t0 = time.perf_counter()
        parsed = _parse(task)
        names: list[str] = []
        why: list[str] = []
        for m in parsed.mentions:
            if m.name not in names:
                names.append(m.name)
                why.append(f"{m.name!r} (a {m.kind.name})" if m.kind and m.kind.name != m.name else repr(m.name))
        if not names:
            names = self._fallback_nouns(parsed.tokens)
            why = [f"{n!r} (not in the vocabulary: the noun after a determiner)" for n in names]
        if not names:
            self._fail("extract", None, {"task": task}, "no object noun found in the task", t0)
        ans = ObjectsAnswer(objects=names)
        self._record("extract", None, {"task": task}, "vocabulary nouns in order of mention: " + ", ".join(why),
                     ans, t0)
        return ans

    @staticmethod
    def _fallback_nouns(tokens: list[str]) -> list[str]:
        stop = _BOUNDARY | _INSTRUMENT_PREPS | _PLACE_PREPS | _DETERMINERS | {"and", "or", "from", "of", "for", "by"}
        heads: list[str] = []
        for i, t in enumerate(tokens):
            if t not in _DETERMINERS:
                continue
            j = i + 1
            phrase = []
            while j < len(tokens) and tokens[j].isalpha() and tokens[j] not in stop and _verb_class(tokens[j]) is None:
                phrase.append(tokens[j])
                j += 1
            if phrase:
                heads.append(_plain_singular(phrase[-1]))
        good = [h for h in heads if h not in _NON_GRASPABLE and h not in _CONTENTS and h not in _PART_WORDS]
        if not good:
            good = [h for h in heads if h not in _NON_GRASPABLE and h not in _PART_WORDS]
        out: list[str] = []
        for h in good:
            if h not in out:
                out.append(h)
        return out

    # -- allocation ----------------------------------------------------------------------------

    def allocate(self, request: AllocationRequest) -> AllocationAnswer:
        t0 = time.perf_counter()
        req_info = {"task": request.task, "objects": [_summary(o) for o in request.objects]}
        if not request.objects:
            self._fail("allocate", None, req_info, "no objects to allocate", t0)
        parsed = _parse(request.task)
        objs = list(request.objects)
        kinds = [_kind(o.name) for o in objs]
        ments = [_match_mention(o.name, parsed.mentions) for o in objs]
        ctxs = [(_context(parsed.tokens, parsed.mentions, parsed.mentions[k]) if k is not None
                 else _Context(None, None, None)) for k in ments]
        explicit = [parsed.explicit.get(k) if k is not None else None for k in ments]
        if len(objs) == 1 and explicit[0] is None and parsed.explicit:
            explicit[0] = next(iter(parsed.explicit.values()))  # a single object: the hands are for it
        if len(objs) == 1:
            arm, why = self._allocate_one(objs[0], kinds[0], ctxs[0], explicit[0], parsed)
            arms, whys = [arm], [why]
        else:
            arms, whys = self._allocate_many(objs, kinds, ctxs, explicit)
        ans = AllocationAnswer(objects=[ObjectArm(name=o.name, arm=a) for o, a in zip(objs, arms)])
        problem = check_allocation(request, ans)
        if problem:
            self._fail("allocate", None, req_info, problem, t0)
        why = "; ".join(f"{o.name} -> {a}: {w}" for o, a, w in zip(objs, arms, whys))
        self._record("allocate", None, req_info, why, ans, t0)
        return ans

    @staticmethod
    def _allocate_one(o: ObjectSummary, kind: Kind | None, ctx: _Context, explicit: str | None,
                      parsed: _Parsed) -> tuple[str, str]:
        ext = np.asarray(o.extent, dtype=float)
        longest, shorter = float(ext[0]), float(ext[1])
        small = longest < 0.15
        one_hand_said = explicit == "one"
        what = o.name if kind is None or kind.name == o.name else f"{o.name} (a {kind.name})"
        if explicit in ("left", "right", "bimanual"):
            return explicit, f"the sentence says which hand(s): {explicit}"
        if _opening(parsed, kind):
            return "bimanual", f"opening a {what} takes two hands: one holds it, the other turns or lifts the top"
        if kind is not None and kind.tool:
            return "right", f"a {what} is a tool: the dominant right hand"
        if ctx.relation == "instrument" or ctx.verb_class == "use" and ctx.relation is None:
            return "right", "the instrument of the task: the dominant right hand"
        if kind is not None and kind.two_hands and not small and not one_hand_said:
            return "bimanual", f"a {what} is carried with two hands"
        if (kind is not None and kind.transport_two_hands and ctx.verb_class in ("transport", "handover")
                and not one_hand_said):
            return "bimanual", f"picking up or carrying a {what} takes both hands (heavy, a handle on each side)"
        if ctx.verb_class == "hold":
            return "left", f"held still ({ctx.verb!r}): the left arm stabilises"
        wide = longest > 0.25 and shorter > 0.07
        bulky = float(np.prod(ext)) > 0.006
        if (wide or bulky) and not (kind is not None and kind.one_hand) and not one_hand_said:
            return "bimanual", (f"{'wide' if wide else 'bulky'} ({100 * longest:.0f} x {100 * shorter:.0f} x "
                                f"{100 * ext[2]:.0f} cm): both hands")
        if ctx.relation == "place" or ctx.verb_class == "fill":
            return "left", "it receives (a place or the thing filled): the left arm holds it"
        if ctx.verb_class in ("pour", "active", "handover") or ctx.relation == "source":
            return "right", f"the active role ({ctx.verb or ctx.relation!r}): the dominant right hand"
        y = float(np.asarray(o.center, dtype=float)[1])
        side = _side_of(o)
        return side, f"no role words: the arm on its side (y = {y:+.2f} m)"

    @staticmethod
    def _allocate_many(objs, kinds, ctxs, explicit) -> tuple[list[str], list[str]]:
        n = len(objs)
        has_instrument = any(c.relation == "instrument" or (c.verb_class == "use" and c.relation is None)
                             for c in ctxs)
        has_cover = [k is not None and k.cover for k in kinds]
        has_container = [k is not None and k.container for k in kinds]
        scores, whys = [], []
        for i in range(n):
            c, k = ctxs[i], kinds[i]
            s, why = 0.0, []
            if c.relation == "instrument" or (c.verb_class == "use" and c.relation is None):
                s, why = 3.0, ["the instrument (+3)"]
            elif c.relation == "source":
                if c.verb_class in ("pour", "fill"):
                    s, why = 2.0, ["poured from (+2)"]
                else:
                    s, why = -1.0, ["taken from (-1)"]
            elif c.relation == "place":
                s, why = -2.0, ["a place, receives (-2)"]
            elif c.verb_class == "hold":
                s, why = -3.0, [f"held ({c.verb!r}, -3)"]
            elif c.verb_class == "pour":
                s, why = 2.0, ["poured (+2)"]
            elif c.verb_class == "fill":
                s, why = -2.0, ["filled (-2)"]
            elif c.verb_class == "active":
                s, why = (-1.0, [f"acted upon ({c.verb!r} with an instrument, -1)"]) if has_instrument else \
                    (1.0, [f"active ({c.verb!r}, +1)"])
            elif c.verb_class in ("transport", "handover"):
                s, why = 1.0, [f"moved ({c.verb!r}, +1)"]
            others = [j for j in range(n) if j != i]
            if has_cover[i] and any(has_container[j] for j in others):
                s += 2.0
                why.append("a lid lifted off its container (+2)")
            if has_container[i] and any(has_cover[j] for j in others):
                s -= 1.0
                why.append("a container held while its lid moves (-1)")
            if k is not None and k.tool:
                s += 0.5
                why.append("a tool (+0.5)")
            scores.append(s)
            whys.append(", ".join(why) or "no role words (0)")
        arms: list[str | None] = [None] * n
        reasons = [""] * n
        for i, e in enumerate(explicit):
            if e in ("left", "right", "bimanual"):
                arms[i], reasons[i] = e, f"the sentence says {e}"
        rest = [i for i in range(n) if arms[i] is None]
        used = {a for a in arms if a is not None}
        if "bimanual" in used:
            used |= {"left", "right"}
        y = [float(np.asarray(o.center, dtype=float)[1]) for o in objs]
        if len(rest) == 1 and len(used) == 1 and used <= {"left", "right"}:
            i = rest[0]
            arms[i] = "right" if "left" in used else "left"
            reasons[i] = f"the other arm ({whys[i]})"
        elif len(rest) >= 2 or (rest and not used):
            # Highest role score -> right; ties: the tool, then the one further right (smaller y).
            order = sorted(rest, key=lambda i: (-scores[i], -(kinds[i] is not None and kinds[i].tool), y[i]))
            if len(order) >= 2:
                a, b = order[0], order[-1]
                if scores[a] == scores[b] and (kinds[a] is not None and kinds[a].tool) == (kinds[b] is not None
                                                                                            and kinds[b].tool):
                    reasons[a] = f"equal roles ({whys[a]}): the one further right (y = {y[a]:+.2f} m)"
                    reasons[b] = f"equal roles ({whys[b]}): the one further left (y = {y[b]:+.2f} m)"
                else:
                    reasons[a], reasons[b] = f"the most active ({whys[a]})", f"the most passive ({whys[b]})"
                arms[a], arms[b] = "right", "left"
                for i in order[1:-1]:
                    arms[i] = "left" if y[i] > 0 else "right"
                    reasons[i] = f"between the roles: the arm on its side (y = {y[i]:+.2f} m)"
            else:
                i = order[0]
                arms[i] = "left" if y[i] > 0 else "right"
                reasons[i] = f"the arm on its side (y = {y[i]:+.2f} m)"
        for i in range(n):  # anything still open (three or more explicit): by side
            if arms[i] is None:
                arms[i] = "left" if y[i] > 0 else "right"
                reasons[i] = f"the arm on its side (y = {y[i]:+.2f} m)"
        return [str(a) for a in arms], reasons

    # -- cells ---------------------------------------------------------------------------------

    def select_cells(self, requests: list[CellRequest]) -> list[CellAnswer]:
        return [self._cells_one(r) for r in requests]

    def _cells_one(self, req: CellRequest) -> CellAnswer:
        t0 = time.perf_counter()
        info = {"task": req.task, "object": _summary(req.obj), "arm": req.arm, "grid": [req.rows, req.cols],
                "variant": req.variant, "feedback": req.feedback,
                "cells": [{"label": c.label, "n": int(c.num_points)} for c in req.cells if c.num_points > 0]}
        cs = _Cells(req)
        if cs.count == 0:
            self._fail("cells", req.obj.name, info, f"no cell covers the {req.obj.name}", t0)
        if req.arm == "bimanual" and cs.count < 2:
            self._fail("cells", req.obj.name, info, f"only one cell covers the {req.obj.name}: no room for two hands",
                       t0)
        excl, offered = _feedback_cells(req)
        weak = _weak_hands(req)
        kind = _kind(req.obj.name)
        parsed = _parse(req.task)
        if req.arm == "bimanual":
            # Both hands' rules name the part the task needs (a cap and the body, each side of a
            # tray): grasps there that do not hold are no reason to move (no alternative).
            for hand in weak:
                excl[hand], offered[hand] = set(), set()
            left, right, rule = self._bimanual(cs, kind, parsed, req.variant, excl["left"], excl["right"],
                                               offered["left"], offered["right"], req.min_hand_distance)
        else:
            sign = 1.0 if req.arm == "left" else -1.0
            choice = self._single_rule(cs, kind, parsed, sign)
            if req.arm in weak:
                k, moved = _pick_alternative(cs, choice, excl[req.arm], offered[req.arm])
                rule = f"{req.arm} hand: {choice.rule}" + (
                    "; its grasps do not hold: another cell the task allows" if moved else
                    "; its grasps do not hold, but no other cell serves the task")
                excl[req.arm], offered[req.arm] = (excl[req.arm], offered[req.arm]) if moved else (set(), set())
            elif req.arm in _optional_hands(req):
                k, moved = _pick_allowed(cs, choice, excl[req.arm], offered[req.arm])
                rule = f"{req.arm} hand: {choice.rule}" + (
                    "; another cell the rule allows" if moved else "; no other cell the rule allows: kept")
                excl[req.arm], offered[req.arm] = (excl[req.arm], offered[req.arm]) if moved else (set(), set())
            else:
                k = _pick(cs, choice, excl[req.arm], offered[req.arm])
                rule = f"{req.arm} hand: {choice.rule}"
            left, right = (k, None) if req.arm == "left" else (None, k)
        for hand in ("left", "right"):
            if excl[hand] and (req.arm in (hand, "bimanual")):
                rule += f" (feedback: not cell(s) {', '.join(sorted(excl[hand], key=int))} for the {hand} hand)"
            if offered[hand] and (req.arm in (hand, "bimanual")):
                rule += f" (feedback: grasps in cell(s) {', '.join(sorted(offered[hand], key=int))} for the {hand} hand)"
        lab = lambda k: [] if k is None else [cs.labels[k]]  # noqa: E731
        ans = CellAnswer(objects=[req.obj.name], num_hands_robot=2 if req.arm == "bimanual" else 1,
                         cell_robot_right=lab(right), cell_robot_left=lab(left))
        problem = check_cells(req, ans)
        if problem:
            self._fail("cells", req.obj.name, info, problem, t0)
        self._record("cells", req.obj.name, info, rule, ans, t0)
        return ans

    @staticmethod
    def _single_rule(cs: _Cells, kind: Kind | None, parsed: _Parsed, sign: float) -> _Choice:
        if kind is None:
            return _rule_centre(cs)
        if kind.cover:
            return _rule_top(cs)
        if kind.grip:
            return _rule_drill(cs)
        if kind.handle_end:
            return _rule_tool_end(cs, kind)
        if kind.handles == 1:
            return _rule_handle(cs, 0.0, "body")
        if kind.handles == 2:
            return _rule_handle(cs, sign, "side", under_lid=not kind.two_hands)
        if kind.seat or kind.two_hands:
            return _rule_side(cs, sign, high_only=kind.seat)
        if kind.wall:
            return _rule_wall(cs, sign)
        if kind.openable:
            return _rule_body(cs)
        return _rule_centre(cs)

    def _bimanual(self, cs: _Cells, kind: Kind | None, parsed: _Parsed, variant: str,
                  excl_left: set[str], excl_right: set[str], prefer_left: set[str] | None = None,
                  prefer_right: set[str] | None = None, apart: float | None = None) -> tuple[int, int, str]:
        if variant == "paper":
            return _paper_pair(cs)  # the paper's rule has one answer: feedback does not change it

        def near(k: int) -> set[str]:
            """Cells whose centres lie closer than ``apart`` to cell k's (k's own among them): the
            second hand avoids them, or the pair choice finds no two grasps far enough apart (a
            bottle's shoulder, the fullest cell, next to its cap). When every cell is near, the
            filters relax as for any exclusion."""
            if not apart:
                return {cs.labels[k]}
            d = np.linalg.norm(cs.c - cs.c[k], axis=1)
            return {cs.labels[j] for j in np.flatnonzero(d < apart)} | {cs.labels[k]}

        if _opening(parsed, kind):
            top = _rule_top(cs)
            right = _pick(cs, top, excl_right, prefer_right)
            if kind is not None and kind.handles == 2:
                hold = _rule_handle(cs, 1.0, "side", under_lid=True)
            elif kind is not None and (kind.two_hands or kind.seat):
                hold = _rule_side(cs, 1.0)
            else:
                hold = _rule_body(cs, 1.0)
            left = _pick(cs, hold, excl_left | near(right), prefer_left)
            return left, right, f"opening: right hand on the {top.rule}; left hand holds: {hold.rule}"
        # Carrying: each hand on its own side (base y), preferring thin protrusions (handles).
        high = kind is not None and kind.seat
        pool, seat_z = _seat_band(cs) if high else (cs.solid.copy(), 0.0)
        if not pool.any():
            pool = cs.solid.copy()
        prot = cs.protrusions() & pool
        y = cs.c[:, 1]
        side = (y - cs.yc) / cs.yspan
        # A fuller cell beats a thin silhouette strip; a raised cell (a handle) beats one at table
        # level (a tray's foot) when nearly as far out.
        bonus = 0.1 * prot + 0.3 * cs.n / cs.nmax - 0.1 * (cs.bottom < 0.1 * cs.H)
        if high:  # a stool's seat edge, not a cell that runs down a leg (half-way to the floor)
            bonus = bonus - 0.15 * (cs.bottom < 0.5 * seat_z)
            bonus = bonus - 0.3 * (cs.top > seat_z + cs.H / 16)  # nor one that runs up a chair's back
        left = _pick(cs, _Choice(side + bonus, pool, ""), excl_left, prefer_left)
        right = _pick(cs, _Choice(-side + bonus, pool, ""), excl_right | near(left), prefer_right)
        what = "cells at the seat's height" if high else "well-populated cells, thin protrusions (handles) first"
        return left, right, (f"carrying with both hands: each hand on its own side, among {what}: left hand "
                             f"the largest y ({y[left]:+.3f} m{', a handle' if prot[left] else ''}), right hand the "
                             f"smallest ({y[right]:+.3f} m{', a handle' if prot[right] else ''})")

    # -- grounding -----------------------------------------------------------------------------

    def ground(self, request: GroundingRequest) -> GroundingAnswer:
        t0 = time.perf_counter()
        marks = sorted(request.marks)
        info = {"task": request.task, "names": list(request.names),
                "marks": {str(m): _summary(request.marks[m]) for m in marks}}
        names = list(request.names)
        if not names:
            self._fail("ground", None, info, "no names to ground", t0)
        if not marks:
            self._fail("ground", None, info, "no marks to choose from", t0)
        kinds = [_kind(n) for n in names]
        bottoms = {m: float(np.asarray(request.marks[m].center, dtype=float)[2]
                            - np.asarray(request.marks[m].extent, dtype=float)[2] / 2) for m in marks}
        floor = min(bottoms.values())
        C = np.array([[self._fit_cost(kinds[i], request.marks[m], bottoms[m] - floor) for m in marks]
                      for i in range(len(names))])
        covers = [i for i, k in enumerate(kinds) if k is not None and k.cover
                  and any(kk is not None and kk.container for j, kk in enumerate(kinds) if j != i)]
        known = [i for i in range(len(names)) if i not in covers and kinds[i] is not None]
        unknown = [i for i in range(len(names)) if kinds[i] is None]
        got: dict[int, int] = {}
        why: dict[int, str] = {}
        missing: dict[int, str] = {}  # name index -> why no mark is it
        if known:
            # Marks beyond the margin are never assigned: a name with no mark within it is not found.
            # Within it, the shape evidence and typical sizes also count.
            prefer = np.array([[self._preference(kinds[i], request.marks[m], names[i]) for m in marks]
                               for i in known])
            feasible = np.where(C[known] <= GROUNDING_MARGIN, C[known] + prefer, GROUNDING_MARGIN + 1e3)
            rows, cols = _assign(feasible)
            for r, c in zip(rows, cols):
                if C[known[r], c] <= GROUNDING_MARGIN:
                    got[known[r]], why[known[r]] = int(c), "optimal assignment"
            for i in known:
                if i in got:
                    continue
                best = int(np.argmin(C[i]))
                if C[i, best] > GROUNDING_MARGIN:
                    missing[i] = (f"no candidate fits the size of a {kinds[i].name} ({_fmt_prior(kinds[i].prior)}): the "
                                  f"closest, mark {marks[best]} ({_fmt_cm(request.marks[marks[best]].extent)}), is off "
                                  f"by a factor {math.exp(C[i, best]):.1f} (at most {math.exp(GROUNDING_MARGIN):.1f})")
                else:
                    taken = [names[j] for j, c in got.items() if c == best]
                    missing[i] = (f"nothing left: the candidates that fit a {kinds[i].name} are taken "
                                  f"(mark {marks[best]} by {', '.join(taken) or 'another name'})")
        share_cost = 0.7
        for i in covers:
            used = set(got.values())
            free = [c for c in range(len(marks)) if c not in used]
            containers = [got[j] for j in known if j in got and kinds[j].container]
            own = min(free, key=lambda c: C[i, c]) if free else None
            if own is not None and C[i, own] <= GROUNDING_MARGIN and (C[i, own] < share_cost or not containers):
                got[i], why[i] = own, "a lid-shaped mark of its own"
            elif containers:
                got[i], why[i] = containers[0], "touching its container: one proposal, shared"
            else:
                missing[i] = f"no lid-shaped candidate and its container was not found"
        # Names the vocabulary does not know: their size means nothing here. One such name takes the
        # one candidate left over, if exactly one is; otherwise it is not guessed.
        left = [c for c in range(len(marks)) if c not in set(got.values())]
        for i in unknown:
            if len(unknown) == 1 and len(left) == 1:
                got[i], why[i] = left[0], "not in the vocabulary; the only candidate left"
            else:
                missing[i] = (f"{names[i]!r} is not in the rules reasoner's vocabulary (docs/planning.md) and "
                              f"{len(left)} candidates are left: not guessed (pin it with --objects "
                              f"'{names[i]}=MARK', or use a VLM's grounding)")
        ans = GroundingAnswer(objects=[ObjectMark(name=names[i], mark=int(marks[got[i]]) if i in got else None,
                                                  reason=None if i in got else missing[i])
                                       for i in range(len(names))])
        problem = check_grounding(request, ans)
        if problem:
            self._fail("ground", None, info, problem, t0)
        resp = "; ".join(
            (f"{names[i]} -> mark {marks[got[i]]} ({_fmt_cm(request.marks[marks[got[i]]].extent)}, "
             f"{'prior of a ' + kinds[i].name if kinds[i] else 'unknown kind'}, cost {C[i, got[i]]:.2f}, {why[i]})")
            if i in got else f"{names[i]} -> not found ({missing[i]})"
            for i in range(len(names)))
        self._record("ground", None, info, "size priors + optimal assignment: " + resp, ans, t0)
        return ans

    @staticmethod
    def _preference(kind: Kind, s: ObjectSummary, name: str | None = None) -> float:
        """What the assignment adds to a fitting candidate's size cost: a contradicting top
        for an open kind (:data:`TOP_MISMATCH_COST`), a round body without the side handle of a
        handled kind (:data:`HANDLE_MISSING_COST`; half of it when the handle cannot be measured,
        :data:`HANDLE_UNMEASURED_COST`), a profile without the pistol grip of a gripped kind
        (:data:`GRIP_MISSING_COST`) and the distance from the typical size
        (:data:`TYPICAL_SIZE_WEIGHT`, the height weighted twice: :data:`TYPICAL_SIDE_WEIGHTS`). ``name``: the name being grounded (a glass is a handleless cup)."""
        cost = 0.0
        if kind.open_top and float(s.rim_rise) < CLOSED_RIM_RISE:
            cost += TOP_MISMATCH_COST  # NaN compares False: an unmeasured top says nothing
        handled = kind.handles == 1 and (name is None or _plain_name(name) not in HANDLELESS_NAMES)
        if handled and float(s.handle_share) < HANDLE_SHARE:
            cost += HANDLE_MISSING_COST
        elif handled and math.isnan(float(s.handle_share)):
            cost += HANDLE_UNMEASURED_COST  # not round, or not measured: even odds
        if kind.grip and float(s.grip_waist) > GRIP_WAIST:
            cost += GRIP_MISSING_COST  # NaN compares False: an unmeasured profile says nothing
        if kind.upright and float(s.grip_waist) < GRIP_SHOWN:
            cost += GRIP_SHOWN_COST  # a pistol grip under a body: not an object standing on its base
        for v, (lo, hi), w in zip(np.asarray(s.extent, dtype=float), kind.prior, TYPICAL_SIDE_WEIGHTS):
            half = 0.5 * math.log(hi / lo)
            cost += w * TYPICAL_SIZE_WEIGHT * min(1.0, abs(math.log(max(v, 1e-3) / math.sqrt(lo * hi))) / half)
        return cost

    @staticmethod
    def _fit_cost(kind: Kind | None, s: ObjectSummary, raised: float) -> float:
        if kind is None:
            return 0.0
        ext = np.asarray(s.extent, dtype=float)

        def off(v: float, rng) -> float:
            v = max(float(v), 1e-3)
            return max(0.0, math.log(rng[0] / v), math.log(v / rng[1]))

        cost = off(ext[0], kind.prior[0]) + off(ext[1], kind.prior[1])
        # A candidate raised above the table may be the visible top of something standing on it (a
        # stool's seat over thin legs): its height is then up to its top above the table.
        cost += min(off(ext[2], kind.prior[2]), off(ext[2] + raised, kind.prior[2]))
        if kind.cover:
            cost += 0.3 if raised < 0.02 else 0.0
        elif raised > 0.05 and not kind.seat:
            # Raised: it sits on something. Not a seat: a stool's top is often a proposal apart
            # from its thin legs, and is raised by them.
            cost += 0.5
        return cost


#: Kinds whose lid lifts off as an object of its own (a pot's; a jar's or a box's lid is a part of it).
_LIFTED_LID_KINDS = {"pot"}


def lids_to_find(task: str, names: list[str]) -> list[str]:
    """The names whose lid the task lifts off (opening a pot, "uncover the casserole") when no
    lid or cover is named: the planner looks for that lid in the geometry (:func:`lid_on`,
    :func:`lid_knob`); the words alone never add one."""
    parsed = _parse(task)
    kinds = [_kind(n) for n in names]
    if any(k is not None and k.cover for k in kinds):
        return []
    return [n for n, k in zip(names, kinds) if k is not None and k.name in _LIFTED_LID_KINDS and _opening(parsed, k)]


def lid_on(container: ObjectSummary, marks: dict[int, ObjectSummary]) -> int | None:
    """The mark that is a lid resting on ``container``, or None: it fits a lid's size prior (within
    :data:`GROUNDING_MARGIN`), its centre lies over the container's footprint (within half its
    shorter side of the container's axis) and it sits at the container's top (its bottom no lower
    than a quarter of the container's height under that top, its top above it). The best-fitting
    one when several do."""
    lid = _kind("lid")
    c, e = np.asarray(container.center, dtype=float), np.asarray(container.extent, dtype=float)
    top = c[2] + e[2] / 2
    best, cost = None, GROUNDING_MARGIN
    for m, s in sorted(marks.items()):
        sc, se = np.asarray(s.center, dtype=float), np.asarray(s.extent, dtype=float)
        if s.proposal == container.proposal or np.linalg.norm(sc[:2] - c[:2]) > e[1] / 2:
            continue
        bottom, stop = sc[2] - se[2] / 2, sc[2] + se[2] / 2
        if bottom < top - 0.25 * e[2] or stop <= top:
            continue
        k = RulesReasoner._fit_cost(lid, s, bottom - (c[2] - e[2] / 2))  # raised above the container's floor
        if k <= cost:
            best, cost = m, k
    return best


def lid_knob(heights: np.ndarray, radial: np.ndarray, radius: float) -> bool:
    """A lid's knob on an object's top (a lid on a pot that is one proposal with it): over the
    middle of the footprint (within half the radius of the axis), points stand above the top
    surface (the median height of the points in the top quarter of the height) by more than 5 % of
    the radius, at least 10 of them and 0.2 % of the object's points. A pot without a lid has an
    open rim or a flat top, with nothing standing above it; a lid without a knob is not seen, and
    nothing is assumed. ``heights`` above the support plane and ``radial`` from the vertical axis,
    per point; ``radius`` half the object's shorter horizontal side, metres."""
    heights, radial = np.asarray(heights, dtype=float), np.asarray(radial, dtype=float)
    if len(heights) == 0 or radius <= 0:
        return False
    top = float(heights.max())
    upper = heights >= 0.75 * top
    surface = float(np.median(heights[upper]))
    knob = (radial < 0.5 * radius) & (heights > surface + 0.05 * radius)
    return bool(knob.sum() >= max(10, 0.002 * len(heights)))


def size_prior_check(name: str, summary: ObjectSummary) -> str | None:
    """Why the candidate ``summary`` does not fit ``name``'s size prior beyond
    :data:`GROUNDING_MARGIN` (None when it fits, or the vocabulary does not know the name): for
    groundings that did not come from the priors (a VLM's, masks, pins), so none passes unsaid."""
    kind = _kind(name)
    if kind is None:
        return None
    cost = RulesReasoner._fit_cost(kind, summary, 0.0)
    if cost <= GROUNDING_MARGIN:
        return None
    return (f"its candidate ({_fmt_cm(summary.extent)}) is off the size of a {kind.name} "
            f"({_fmt_prior(kind.prior)}) by a factor {math.exp(cost):.1f} (at most {math.exp(GROUNDING_MARGIN):.1f})")


def _assign(cost: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rows and columns of a least-total-cost assignment of the rows of ``cost`` (n, m) to
    distinct columns (min(n, m) pairs, rows ascending), as ``scipy.optimize.linear_sum_assignment``.

    scipy's sparse-graph matching solves the same problem; it is used because the grounding
    already loads ``scipy.sparse`` and ``scipy.optimize`` would add a tenth of a second to every
    ``dualgrasp plan`` (issue 16). Its weights must be positive (a zero is no edge), hence the shift,
    which changes no assignment's rank: every assignment has min(n, m) pairs.
    """
    from scipy.sparse import csr_matrix
    from scipy.sparse.csgraph import min_weight_full_bipartite_matching

    cost = np.asarray(cost, dtype=float)
    if cost.size == 0:
        return np.zeros(0, dtype=np.intp), np.zeros(0, dtype=np.intp)
    rows, cols = min_weight_full_bipartite_matching(csr_matrix(cost - cost.min() + 1.0))
    order = np.argsort(rows)
    return rows[order], cols[order]


def _fmt_prior(prior) -> str:
    return " x ".join(f"{100 * lo:.0f}-{100 * hi:.0f}" for lo, hi in prior) + " cm"


def _fmt_cm(x) -> str:
    return " x ".join(f"{100 * float(v):.0f}" for v in np.asarray(x, dtype=float)) + " cm"

r"""Complete and irreducible parameter sets generated from a robot's joint structure.

Paper, Section 3. From a joint-structure file (SPEC's robot schema with no
``param`` keys) the complete, redundant model of eq. (4) is built,

.. math::
    T = [T_x T_y T_z R_x R_y R_z]_0 \cdot
        \prod_{J} \big( E_J(q_J + \Delta q_J) \cdot L_J \big) \cdot
        [T_x T_y T_z R_x R_y R_z]_{tool},

with :math:`L_J = [T_u T_v R_u R_v]` after a revolute joint and
:math:`L_J = [R_u R_v]` after a prismatic one (u, v the coordinate axes
orthogonal to the joint axis :math:`e_J`), and its non-identifiable
parameters are eliminated by a rank-revealing greedy selection of the columns
of the measurement Jacobian in the paper's preference order:

1. the tracker station pose (6) and the tool points (3 per point): the base and
   the tool, which the identification estimates separately (Remarks 1, 4, 5);
2. the base and tool transforms (always dependent on 1);
3. the joint offsets :math:`\Delta q_1 \dots \Delta q_n` (kept before any link
   parameter: the Section 3 rules eliminate link terms, never offsets;
   :math:`\Delta q_1`, :math:`\Delta q_n` fall into base and tool, Remark 2);
4. the link parameters, link 1 to link n, translations before rotations, each
   by axis x, y, z (a later link's term is the one eliminated: "k minimum").

A column is eliminated when it lies in the span of the columns kept before it.
On the KR-270 this reproduces the rules literally with the two clarifications
of the issue (a translation along the last joint's axis in the link before it
merges into the tool; for parallel consecutive axes the translation
perpendicular to the nominal common normal goes), and it also settles skew
axes and prismatic pairs, which the rules do not cover.

Placement (the frame in which each link parameter acts): link J's parameters
sit right after joint J's element, the translations first, then the
rotations, so that a rotation acts at the end of the segment's leading run of
translations. A structure element of the same transform in that leading run
(translations and zero rotations) becomes the parameter and keeps its nominal
value (``Tx 1150`` -> ``px2 = 1150``); every other structure element stays a
fixed transform with its nominal value. Names follow SPEC: ``dqJ``; ``pxJ
pyJ pzJ phixJ phiyJ phizJ`` for link J (after joint J). Eliminated base and
tool terms, which never reach a robot file, are named with suffix ``0``
(base, link 0) and ``tool``.
"""

from dataclasses import dataclass

import numpy as np

from .chain import ChainElement
from .errors import RobotFileError
from .identifiability import (IdentifiabilityReport, check_identifiability, column_rank_report,
                              greedy_column_selection, random_configurations)
from .unknowns import Unknowns, measurement_jacobian

__all__ = ["Candidate", "CompleteModel", "Reduction", "build_complete_model", "reduce_structure",
           "reduce_structure_file", "load_structure", "section3_rules"]

_AXES = "xyz"


@dataclass(frozen=True)
class Candidate:
    """One parameter of the complete model (eq. 4).

    Attributes
    ----------
    name : str
        SPEC name (``px2``, ``dq3``), or ``px0 .. phiz0`` for the base and
        ``pxtool .. phiztool`` for the tool.
    group : str
        ``"base"``, ``"joint"``, ``"link"`` or ``"tool"``.
    number : int
        Joint/link number J (0 for the base, n + 1 for the tool).
    transform : str
        ``Tx Ty Tz Rx Ry Rz``.
    element : int
        Index of the element carrying it in the complete chain.
    from_structure : bool
        True when the element is one of the structure's own (it then keeps its
        nominal value as a fixed transform if the parameter is eliminated).
    """

    name: str
    group: str
    number: int
    transform: str
    element: int
    from_structure: bool


@dataclass(frozen=True)
class CompleteModel:
    """The complete, redundant model of a structure.

    Attributes
    ----------
    robot : Robot
        Every candidate is a parameter of it (model order = chain order).
    candidates : tuple of Candidate
        In chain order.
    structure : Robot
        The joint structure it was built from.
    """

    robot: object
    candidates: tuple
    structure: object

    def preference_order(self):
        """Candidates most preferred first: base, tool, joint offsets, links 1..n."""
        rank = {"base": 0, "tool": 1, "joint": 2, "link": 3}
        keyed = sorted(enumerate(self.candidates), key=lambda ic: (rank[ic[1].group], ic[0]))
        return [c for _, c in keyed]


@dataclass
class Reduction:
    r"""Outcome of :func:`reduce_structure`.

    Attributes
    ----------
    robot : Robot
        The generated robot: principal parameters only.
    complete : CompleteModel
    kept : tuple of str
        Principal parameters, in model order.
    eliminated : list of (Candidate, list of (name, coefficient))
        Each eliminated candidate c with its equivalent in kept unknowns,
        :math:`h_c = \sum_k a_k h_k` in physical units: one unit of c (mm or
        deg) moves every reference point like :math:`a_k` units of each
        unknown k (terms that matter, largest first).
    check : IdentifiabilityReport
        Rank check of the generated robot with station and tool columns.
    put_back : dict name -> IdentifiabilityReport
        Rank check of the generated robot with that one eliminated parameter added.
    base_rank : int
        Rank with the kept parameters, station and tool columns: adding an
        eliminated parameter must leave it unchanged.
    nuisance_dependent : list of (name, list of (name, coefficient))
        Station or tool-point unknowns that depend on the other ones (then no
        robot parameter can make the set identifiable: fix base or tool).
    rules : dict name -> str
        What the literal Section 3 rules eliminate (:func:`section3_rules`).
    """

    robot: object
    complete: CompleteModel
    kept: tuple
    eliminated: list
    check: IdentifiabilityReport
    put_back: dict
    base_rank: int
    nuisance_dependent: list
    rules: dict

    @property
    def rule_mismatch(self):
        """(eliminated numerically without a rule, eliminated by a rule yet kept)."""
        eliminated = {c.name for c, _ in self.eliminated}
        return (sorted(eliminated - set(self.rules), key=self._order),
                sorted(set(self.rules) - eliminated, key=self._order))

    def _order(self, name):
        return [c.name for c in self.complete.candidates].index(name)

    @property
    def put_back_failures(self):
        """Eliminated parameters that would raise the rank if put back (none, if the reduction is right)."""
        return [n for n, r in self.put_back.items() if r.rank > self.base_rank]

    @property
    def verified(self):
        """Full rank, and rank deficient with any eliminated parameter put back."""
        return self.check.full_rank and not self.put_back_failures

    def report(self):
        """Plain-text account of the reduction: counts, kept, eliminated with reasons, checks."""
        c = self.complete
        n_joints = c.structure.n_joints
        counts = {g: sum(1 for x in c.candidates if x.group == g) for g in ("base", "joint", "link", "tool")}
        lines = [
            f"{c.structure.name}: complete model (eq. 4) with {len(c.candidates)} parameters "
            f"(base {counts['base']}, joint offsets {counts['joint']}, links {counts['link']}, "
            f"tool {counts['tool']}) for {n_joints} joints "
            f"({', '.join(c.structure.joint_types)}), {c.structure.n_points} tool point(s)",
            f"kept {len(self.kept)} principal parameters: {' '.join(self.kept)}",
            f"eliminated {len(self.eliminated)} (station S1 = base, tool points = tool):",
        ]
        for cand, combo in self.eliminated:
            what = " ".join(f"{k:+.4g}*{n}" for n, k in combo) or "0 (no effect on the measurements)"
            why = self.rules.get(cand.name, "no Section 3 rule applies; numerically dependent")
            lines.append(f"  {cand.name:<9} ({cand.group} {cand.transform}) = {what}   [{why}]")
        lines.append(f"check: {self.check.summary()}")
        for name, combo in self.nuisance_dependent:
            what = " ".join(f"{k:+.4g}*{n}" for n, k in combo) or "0"
            lines.append(f"note: the station and tool points alone cannot be told apart: {name} = {what}; "
                         f"treat the base or the tool as known")
        unruled, overruled = self.rule_mismatch
        if not unruled and not overruled:
            lines.append("rules: the literal Section 3 rules (with the clarifications) eliminate exactly these")
        if overruled:
            lines.append(f"rules: a Section 3 rule would also eliminate {' '.join(overruled)}, "
                         f"which is identifiable here (kept)")
        bad = self.put_back_failures
        if bad:
            lines.append(f"put-back check FAILED: adding {' '.join(bad)} raises the rank (not eliminated "
                         f"for a reason)")
        else:
            lines.append(f"put-back check: each of the {len(self.put_back)} eliminated parameters, "
                         f"added back, adds no rank (the Jacobian becomes rank deficient)")
        return "\n".join(lines)


def load_structure(path):
    """Read a joint-structure file: SPEC's robot schema without ``param`` keys.

    Raises
    ------
    RobotFileError
        Naming the file and the key, for any schema defect or a ``param`` key.
    """
    from .robot_file import load_robot

    structure = load_robot(path)
    for i, e in enumerate(structure.chain):
        if e.param is not None:
            raise RobotFileError(structure.source, f"chain[{i}].param",
                                 "a joint-structure file has no param keys; remove them "
                                 "(reduce generates the parameters)")
    return structure


def _param_name(group, number, transform):
    kind, axis = transform[0], _AXES.index(transform[1])
    suffix = {"base": "0", "tool": "tool"}.get(group, str(number))
    return ("p" if kind == "T" else "phi") + _AXES[axis] + suffix


def _link_elements(segment, number, t_axes, r_axes, source=None):
    """Complete-model elements of one link: (element, name or None, from_structure).

    ``segment`` holds the structure's fixed elements between joint J and joint
    J + 1 (or the flange). The leading run of translations and zero rotations is
    laid out as: translations by axis (a candidate absorbing the first structure
    element of its transform), then rotations by axis; the rest follows unchanged.
    A candidate keeps the ``source`` of the element it absorbs; a new one gets
    that of the segment's first element that has one, else ``source`` (where an
    imported robot's segment ends: the next joint's origin).
    """
    default = next((e.source for e in segment if e.source is not None), source)
    lead = 0
    while lead < len(segment) and (segment[lead].kind == "T" or segment[lead].value == 0.0):
        lead += 1
    prefix, rest = list(segment[:lead]), list(segment[lead:])
    out = []
    for kind, axes in (("T", t_axes), ("R", r_axes)):
        for axis in range(3):
            same = [e for e in prefix if e.kind == kind and e.axis == axis]
            transform = f"{kind}{_AXES[axis]}"
            if axis in axes:
                name = _param_name("link", number, transform)
                if same:
                    first = same.pop(0)
                    out.append((ChainElement(transform, first.value, param=name, source=first.source),
                                name, True))
                else:
                    out.append((ChainElement(transform, 0.0, param=name, source=default), name, False))
            out += [(e, None, True) for e in same]
    out += [(e, None, True) for e in rest]
    return out


def build_complete_model(structure):
    """The complete, redundant model (eq. 4) of a joint structure.

    Parameters
    ----------
    structure : Robot
        Joint structure: fixed transforms with nominal values [mm, deg] and
        joint elements with limits; no parameters.

    Returns
    -------
    CompleteModel
    """
    chain = list(structure.chain)
    joint_at = {e.joint: i for i, e in enumerate(chain) if e.joint is not None}
    n = len(joint_at)
    order = [joint_at[k] for k in range(1, n + 1)]
    if order != sorted(order):
        raise RobotFileError(structure.source, "chain", "joints must appear in the chain in the order 1..n")

    laid = []  # (element, name or None, from_structure, group, number)
    for axis in range(6):
        transform = ("T" if axis < 3 else "R") + _AXES[axis % 3]
        name = _param_name("base", 0, transform)
        laid.append((ChainElement(transform, 0.0, param=name), name, False, "base", 0))
    laid += [(e, None, True, None, 0) for e in chain[:order[0]]]
    for k in range(1, n + 1):
        i = joint_at[k]
        e = chain[i]
        name = f"dq{k}"
        laid.append((ChainElement(e.transform, e.value, e.joint, e.direction, e.limits, name,
                                  source=e.source), name, True, "joint", k))
        end = joint_at[k + 1] if k < n else len(chain)
        others = [a for a in range(3) if a != e.axis]
        t_axes = others if e.kind == "R" else []
        after = chain[end].source if k < n else e.source
        laid += [(el, nm, fs, "link" if nm else None, k)
                 for el, nm, fs in _link_elements(chain[i + 1:end], k, t_axes, others, after)]
    for axis in range(6):
        transform = ("T" if axis < 3 else "R") + _AXES[axis % 3]
        name = _param_name("tool", n + 1, transform)
        laid.append((ChainElement(transform, 0.0, param=name), name, False, "tool", n + 1))

    elements = tuple(x[0] for x in laid)
    candidates = tuple(Candidate(nm, g, k, el.transform, i, fs)
                       for i, (el, nm, fs, g, k) in enumerate(laid) if nm is not None)
    robot = structure.replace(chain=elements)
    return CompleteModel(robot, candidates, structure)


def _generated_robot(complete, kept):
    """Chain of the complete model with only ``kept`` as parameters.

    An eliminated candidate that came from the structure stays a fixed element
    with its nominal value; one added by the complete model (value 0) is dropped.
    """
    kept = set(kept)
    by_element = {c.element: c for c in complete.candidates}
    chain = []
    for i, e in enumerate(complete.robot.chain):
        c = by_element.get(i)
        if c is None or c.name in kept:
            chain.append(e)
        elif c.from_structure or e.joint is not None:
            chain.append(ChainElement(e.transform, e.value, e.joint, e.direction, e.limits, source=e.source))
        elif e.value != 0.0:
            chain.append(ChainElement(e.transform, e.value, source=e.source))
    s = complete.structure
    description = ((s.description + "; ") if s.description else "") + \
        "complete and irreducible parameters generated by python -m model reduce"
    return s.replace(chain=tuple(chain), description=description, reduced_for_points=s.n_points)


def section3_rules(complete, angle_tol=1e-9, length_tol=1e-9):
    r"""The paper's elimination rules, applied literally to the nominal geometry.

    Section 3, Step 2, for consecutive joints j - 1, j (axes compared at the
    nominal geometry, joints at zero; ``angle_tol`` on |cos| or |sin|):

    - revolute, :math:`e_j \perp e_{j-1}`: the rotation of link j - 1 about an
      axis parallel to :math:`e_j`;
    - revolute after revolute, :math:`e_j \parallel e_{j-1}`: the translation of link j - k
      (k >= 1 minimal) perpendicular to the axes and to their nominal common
      normal (the issue's clarification; skipped when the axes coincide,
      common normal shorter than ``length_tol`` [mm]);
    - prismatic, :math:`e_j \perp e_{j-1}`: the translation of link j - 1 along
      :math:`e_j`; prismatic, parallel: the translation along :math:`e_j` of
      link j - k, k minimal;

    and the remarks: base and tool terms (Remarks 1, 4, 5: station and tool
    points), :math:`\Delta q_1`, :math:`\Delta q_n` (Remark 2), link n
    (Remark 3), and a translation along the last joint's axis in link n - 1
    (the issue's clarification: it merges into the tool).

    Returns
    -------
    dict name -> str
        The candidates these rules eliminate, each with the rule that does it.
        Skew axes and some prismatic arrangements have no rule: compare with
        the numerical reduction (:attr:`Reduction.rule_mismatch`).
    """
    from .kinematics import evaluate_chain

    chain = complete.robot.chain
    values = np.array([[e.value for e in chain]])
    ev = evaluate_chain([e.kind for e in chain], [e.axis for e in chain], values, record=range(len(chain)))
    axis_of = {i: ev.axes[0, i] for i in range(len(chain))}
    origin_of = {i: ev.origins[0, i] for i in range(len(chain))}
    joints = [i for _, i in sorted((e.joint, i) for i, e in enumerate(chain) if e.joint is not None)]
    n = len(joints)
    kinds = [chain[i].kind for i in joints]
    e = [axis_of[i] for i in joints]
    o = [origin_of[i] for i in joints]
    by_link = {}
    for cand in complete.candidates:
        if cand.group == "link":
            by_link.setdefault(cand.number, []).append(cand)

    def parallel(a, b):
        return abs(abs(float(np.dot(a, b))) - 1.0) < angle_tol

    def candidate(link, kind, direction):
        for cand in by_link.get(link, ()):
            if cand.transform[0] == kind and parallel(axis_of[cand.element], direction):
                return cand
        return None

    rules = {}
    for cand in complete.candidates:
        if cand.group in ("base", "tool"):
            rules[cand.name] = "Remarks 1, 4, 5: " + ("station pose" if cand.group == "base" else "tool points")
        elif cand.group == "link" and cand.number == n:
            rules[cand.name] = "Remark 3: last link, merged into the tool"
    rules["dq1"] = "Remark 2: first joint offset, merged into the base"
    rules[f"dq{n}"] = "Remark 2: last joint offset, merged into the tool"
    last = candidate(n - 1, "T", e[n - 1]) if n >= 2 else None
    if last is not None:
        rules.setdefault(last.name, f"translation along joint {n}'s axis (the last): merged into the tool")
    for j in range(2, n + 1):
        a, b = e[j - 2], e[j - 1]
        perpendicular = abs(float(np.dot(a, b))) < angle_tol
        found, rule = None, None
        if kinds[j - 1] == "R" and perpendicular:
            found = candidate(j - 1, "R", b)
            rule = f"e{j} perpendicular to e{j - 1}: rotation about joint {j}'s axis"
        elif kinds[j - 1] == "R" and kinds[j - 2] == "R" and parallel(a, b):
            d = o[j - 1] - o[j - 2]
            normal = d - np.dot(d, b) * b
            if np.linalg.norm(normal) > length_tol:
                target = np.cross(b, normal / np.linalg.norm(normal))
                for k in range(1, j):
                    found = candidate(j - k, "T", target)
                    if found is not None:
                        break
                rule = f"e{j} parallel to e{j - 1}: translation perpendicular to their common normal"
        elif kinds[j - 1] == "T" and perpendicular:
            found = candidate(j - 1, "T", b)
            rule = f"e{j} perpendicular to e{j - 1}: translation along prismatic joint {j}"
        elif kinds[j - 1] == "T" and parallel(a, b):
            for k in range(1, j):
                found = candidate(j - k, "T", b)
                if found is not None:
                    break
            rule = f"e{j} parallel to e{j - 1}: translation along prismatic joint {j}"
        if found is not None:
            rules.setdefault(found.name, "Section 3 rule, " + rule)
    return rules


def _equivalent(H, target, basis, names, significance=0.02):
    r"""Least-squares :math:`h_t \approx \sum_k a_k h_k` in physical units.

    Terms whose unit-scaled weight :math:`|a_k| \|h_k\| / \|h_t\|` exceeds
    ``significance`` are returned as (name, a_k), largest weight first.
    """
    norms = np.linalg.norm(H, axis=0)
    if norms[target] == 0:
        return []
    B = H[:, basis] / np.where(norms[basis] > 0, norms[basis], 1.0)
    b, *_ = np.linalg.lstsq(B, H[:, target] / norms[target], rcond=None)
    order = np.argsort(-np.abs(b))
    return [(names[basis[i]], float(b[i] * norms[target] / norms[basis[i]]))
            for i in order if abs(b[i]) > significance]


def reduce_structure(structure, n_configs=60, seed=0, rtol=1e-8, check_rtol=1e-9):
    """Complete and irreducible model of a joint structure (paper, Section 3).

    Parameters
    ----------
    structure : Robot
        Joint structure (no parameters); its tool points are the reference
        points the identification will measure.
    n_configs : int
        Random configurations within the joint limits for the stacked Jacobian.
    seed : int
        Seed of ``np.random.default_rng`` for those configurations.
    rtol : float
        Greedy selection threshold on the orthogonal residual of a unit column.
    check_rtol : float
        Singular-value threshold of the rank checks.

    Returns
    -------
    Reduction
    """
    complete = build_complete_model(structure)
    full = complete.robot
    unknowns = Unknowns.build(full, known=())
    rng = np.random.default_rng(seed)
    q = random_configurations(full, n_configs, rng)
    H = measurement_jacobian(full, q, unknowns).reshape(-1, unknowns.size)
    names = unknowns.names
    column = {name: k for k, name in enumerate(names)}
    nuisance = [k for k, name in enumerate(names) if name not in full.parameter_names]
    order = nuisance + [column[c.name] for c in complete.preference_order()]
    selected, _ = greedy_column_selection(H, order, rtol=rtol)
    selected = set(selected)
    kept = tuple(c.name for c in complete.candidates if column[c.name] in selected)
    robot = _generated_robot(complete, kept)

    nuisance_kept, _ = greedy_column_selection(H, nuisance, rtol=rtol)
    nuisance_dependent = [(names[k], _equivalent(H, k, nuisance_kept, names))
                          for k in nuisance if k not in nuisance_kept]
    kept_columns = sorted(nuisance + [column[n] for n in kept])
    base_rank = column_rank_report(H[:, kept_columns], [names[k] for k in kept_columns], rtol=check_rtol).rank
    eliminated, put_back = [], {}
    for c in complete.candidates:
        if c.name in kept:
            continue
        cols = sorted(kept_columns + [column[c.name]])
        put_back[c.name] = column_rank_report(H[:, cols], [names[k] for k in cols], rtol=check_rtol)
        eliminated.append((c, _equivalent(H, column[c.name], kept_columns, names)))
    check = check_identifiability(robot, known=(), n_configs=n_configs, seed=seed, rtol=check_rtol)
    return Reduction(robot, complete, kept, eliminated, check, put_back, base_rank, nuisance_dependent,
                     section3_rules(complete))


def reduce_structure_file(path, **options):
    """``python -m model reduce``: the generated robot and a plain-text report.

    Returns
    -------
    robot : Robot
    report : str
    """
    reduction = reduce_structure(load_structure(path), **options)
    return reduction.robot, reduction.report()

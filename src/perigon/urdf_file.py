"""URDF files: read a serial chain (with yourdfpy) into a `UrdfModel`, write a calibrated one back.

Reading: the chain from ``base_link`` (default: the tree's root) to ``tip_link`` (default: the one
leaf the tree has; several leaves need ``--tip-link``), fixed joints folded into the next movable
joint's origin, and those after the last movable joint into the tip origin. Revolute, continuous
(limits +-inf) and prismatic joints; floating and planar joints, and mimic joints in the chain, are
refused. Metres in the file, millimetres in perigon.

Writing (`write_calibrated_urdf`): the source file with the corrected origins of the chain's
movable joints (and of the last fixed joint before the tip for the tip origin); every other element,
name and comment as in the source (the XML is edited, not regenerated), metres and radians.
"""
from __future__ import annotations

import logging
import math
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

from .errors import InputError
from .urdf_model import MOVABLE, UrdfModel, matrix_rpy

#: what a user installs to read URDFs
INSTALL_HINT = "pip install 'perigon[urdf]' (yourdfpy)"


def _load_yourdfpy(path: str):
    try:
        import yourdfpy
    except ImportError:
        raise InputError(f"reading a URDF needs yourdfpy: {INSTALL_HINT}", path=path) from None
    p = Path(path)
    if not p.is_file():
        raise InputError("no such URDF file", path=path)
    try:
        root = ET.parse(str(p)).getroot()
    except ET.ParseError as exc:
        raise InputError(f"malformed XML: {exc}", path=path) from None
    except OSError as exc:
        raise InputError(f"cannot read the URDF: {exc.strerror or exc}", path=path) from None
    if root.tag != "robot":
        raise InputError(f"not a URDF: the root element is <{root.tag}>, not <robot>", path=path)
    for element in root.iter():
        if element.tag in ("link", "joint") and not element.get("name"):
            raise InputError(f"a <{element.tag}> has no name attribute", path=path)
    # yourdfpy logs (and swallows) what it cannot parse; perigon's own checks below say it in one line
    log = logging.getLogger("yourdfpy")
    level = log.level
    log.setLevel(logging.CRITICAL)
    try:
        return yourdfpy.URDF.load(str(p), build_scene_graph=False, build_collision_scene_graph=False,
                                  load_meshes=False, load_collision_meshes=False)
    except Exception as exc:                       # missing attributes, bad numbers, ...
        text = " ".join(str(exc).split()) or type(exc).__name__
        if isinstance(exc, KeyError):
            text = f"a required attribute {text} is missing"
        raise InputError(f"not a readable URDF: {text[:200]}", path=path) from None
    finally:
        log.setLevel(level)


def _chain_joints(robot, path: str, base_link: str | None, tip_link: str | None):
    """The URDF joints from base_link to tip_link, in order."""
    links = [link.name for link in robot.links]
    if not links:
        raise InputError("the URDF has no links", path=path)
    if len(set(links)) != len(links):
        raise InputError("the URDF names a link twice", path=path)
    by_child, children = {}, {name: [] for name in links}
    for j in robot.joints:
        if j.parent not in children or j.child not in children:
            missing = j.parent if j.parent not in children else j.child
            raise InputError(f"joint {j.name!r} refers to link {missing!r}, which the URDF does not define", path=path)
        if j.child in by_child:
            raise InputError(f"link {j.child!r} is the child of two joints ({by_child[j.child].name!r}, {j.name!r})",
                             path=path)
        by_child[j.child] = j
        children[j.parent].append(j)
    roots = [name for name in links if name not in by_child]
    if len(roots) != 1:
        raise InputError(f"the URDF's links do not form one tree (roots: {', '.join(roots) or 'none'})", path=path)
    if base_link is None:
        base_link = roots[0]
    elif base_link not in children:
        raise InputError(f"--base-link {base_link!r}: no such link (links: {_few(links)})", path=path)
    if tip_link is None:
        leaves = _leaves(base_link, children)
        if len(leaves) != 1:
            raise InputError(f"the URDF has {len(leaves)} leaf links below {base_link!r} ({_few(leaves)}): "
                             "give --tip-link (and --base-link if not the root)", path=path)
        tip_link = leaves[0]
    elif tip_link not in children:
        raise InputError(f"--tip-link {tip_link!r}: no such link (links: {_few(links)})", path=path)
    chain, link = [], tip_link
    while link != base_link:
        if link not in by_child:
            raise InputError(f"--tip-link {tip_link!r} is not below --base-link {base_link!r}", path=path)
        chain.append(by_child[link])
        link = by_child[link].parent
        if len(chain) > len(links):
            raise InputError("the URDF's joints form a loop", path=path)
    return base_link, tip_link, chain[::-1]


def _leaves(base: str, children: dict) -> list[str]:
    out, stack = [], [base]
    while stack:
        link = stack.pop()
        if children[link]:
            stack.extend(j.child for j in children[link])
        else:
            out.append(link)
    return sorted(out)


def _few(names, limit: int = 8) -> str:
    names = list(names)
    return ", ".join(names[:limit]) + (f", ... ({len(names)} in all)" if len(names) > limit else "")


def _origin_mm(joint, path: str) -> np.ndarray:
    t = np.eye(4) if joint.origin is None else np.array(joint.origin, dtype=float)
    if t.shape != (4, 4) or not np.all(np.isfinite(t)):
        raise InputError(f"joint {joint.name!r}: its origin is not finite numbers", path=path)
    t = t.copy()
    t[:3, 3] *= 1000.0
    return t


def read_urdf_chain(path: str | Path, base_link: str | None = None, tip_link: str | None = None):
    """(UrdfModel at nominal, folded) for a URDF file: ``folded`` lists per origin the source joints
    folded into it (fixed ones first, the movable one last; the tip origin: fixed ones only)."""
    path = str(path)
    urdf = _load_yourdfpy(path)
    robot = urdf.robot
    base_link, tip_link, chain = _chain_joints(robot, path, base_link, tip_link)
    names, types, links, axes, limits, origins, folded = [], [], [base_link], [], [], [], []
    pending, pending_joints = np.eye(4), []
    for j in chain:
        if j.type == "fixed":
            pending = pending @ _origin_mm(j, path)
            pending_joints.append(j.name)
            continue
        if j.type not in MOVABLE:
            raise InputError(f"joint {j.name!r} is {j.type}; perigon calibrates revolute, continuous and "
                             "prismatic joints", path=path)
        if j.mimic is not None:
            raise InputError(f"joint {j.name!r} mimics {j.mimic.joint!r}: a mimic joint in the calibrated chain is "
                             "not supported", path=path)
        axis = np.array([1.0, 0.0, 0.0] if j.axis is None else j.axis, dtype=float)
        norm = float(np.linalg.norm(axis))
        if not math.isfinite(norm) or norm < 1e-9:
            raise InputError(f"joint {j.name!r}: its axis is zero or not a number", path=path)
        prismatic = j.type == "prismatic"
        lim = j.limit
        lo, hi = -math.inf, math.inf
        if j.type != "continuous":
            if lim is None or lim.lower is None or lim.upper is None:
                raise InputError(f"joint {j.name!r} ({j.type}) has no <limit lower upper>", path=path)
            lo, hi = float(lim.lower), float(lim.upper)
            if not (math.isfinite(lo) and math.isfinite(hi)) or not lo < hi:
                raise InputError(f"joint {j.name!r}: its limits must satisfy lower < upper, got {lo:g}, {hi:g}",
                                 path=path)
            if prismatic:
                lo, hi = 1000.0 * lo, 1000.0 * hi
        origins.append(pending @ _origin_mm(j, path))
        folded.append(pending_joints + [j.name])
        pending, pending_joints = np.eye(4), []
        names.append(j.name)
        types.append("prismatic" if prismatic else "revolute")
        links.append(j.child)
        axes.append(axis / norm)
        limits.append((lo, hi))
    if not names:
        raise InputError(f"the chain from {base_link!r} to {tip_link!r} has no movable joint", path=path)
    has_tip = bool(pending_joints)
    if has_tip:
        origins.append(pending)
        folded.append(pending_joints)
    origins = np.array(origins)
    m = len(origins)
    model = UrdfModel(name=Path(path).stem, urdf=str(Path(path).resolve()), base_link=base_link, tip_link=tip_link,
                      joint_names=tuple(names), joint_types=tuple(types), links=tuple(links), axes=np.array(axes),
                      xyz=origins[:, :3, 3].copy(), ref_rot=origins[:, :3, :3].copy(), rot=np.zeros((m, 3)),
                      offsets=np.zeros(len(names)), limits=np.array(limits, dtype=float), has_tip=has_tip,
                      description=f"from {Path(path).name}, chain {base_link} -> {tip_link}")
    return model, folded


def load_urdf_robot(path: str | Path, base_link: str | None = None, tip_link: str | None = None) -> UrdfModel:
    """The nominal robot of a URDF chain (see the module docstring)."""
    return read_urdf_chain(path, base_link, tip_link)[0]


def _fmt(v: float) -> str:
    v = float(v)
    return repr(0.0 if v == 0.0 else v)


def calibrated_urdf_text(model: UrdfModel, source: str | Path | None = None) -> str:
    """The source URDF's text with the chain's origins replaced by ``model``'s (metres, radians).

    Each movable joint gets the origin that, after the fixed joints folded in before it, gives the
    model's origin with its zero offset folded in (a URDF has no joint offset: O Rot(a, q + dq) =
    (O Rot(a, dq)) Rot(a, q), exactly); the tip origin goes onto the last fixed joint before the tip."""
    source = str(source or model.urdf)
    nominal, folded = read_urdf_chain(source, model.base_link, model.tip_link)
    if nominal.joint_names != model.joint_names or nominal.n_origins != model.n_origins:
        raise InputError(f"the model's chain ({', '.join(model.joint_names)}) is not the chain of this URDF "
                         f"({', '.join(nominal.joint_names)})", path=source)
    parser = ET.XMLParser(target=ET.TreeBuilder(insert_comments=True))
    try:
        tree = ET.parse(source, parser=parser)
    except (ET.ParseError, OSError) as exc:
        raise InputError(f"not a readable URDF: {exc}", path=source) from None
    joints = {j.get("name"): j for j in tree.getroot().iter("joint") if j.get("type")}
    urdf = _load_yourdfpy(source)
    by_name = {j.name: j for j in urdf.robot.joints}
    wanted = model.offsets_folded().origins()
    for k, names in enumerate(folded):
        before = np.eye(4)
        for name in names[:-1]:
            before = before @ _origin_mm(by_name[name], source)
        own = np.linalg.solve(before, wanted[k])
        element = joints[names[-1]]
        origin = element.find("origin")
        if origin is None:
            origin = ET.SubElement(element, "origin")
        r, p, y = matrix_rpy(own[:3, :3])
        origin.set("xyz", " ".join(_fmt(v / 1000.0) for v in own[:3, 3]))
        origin.set("rpy", " ".join(_fmt(v) for v in (r, p, y)))
    note = ET.Comment(f" perigon: {Path(source).name} with the origins of the chain {model.base_link} -> "
                      f"{model.tip_link} from the model {model.name!r} (metres, radians) ")
    note.tail = "\n  "
    tree.getroot().insert(0, note)
    return '<?xml version="1.0"?>\n' + ET.tostring(tree.getroot(), encoding="unicode") + "\n"

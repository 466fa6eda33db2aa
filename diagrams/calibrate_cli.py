"""``eyehand calibrate``: camera, stereo and hand-eye calibration from real data, written as OpenCV YAML.

    eyehand calibrate camera   --images GLOB --board 9x6 --square S --out FILE.yaml
    eyehand calibrate stereo   --left GLOB --right GLOB --board 9x6 --square S --out FILE.yaml
    eyehand calibrate hand-eye --robot-poses FILE --target-poses FILE --setup eye-in-hand|eye-to-hand --out FILE.yaml

``--board`` counts inner corners (columns x rows, OpenCV's patternSize); ``--square`` is the side of a square in
the length unit you want translations in (default 1: board squares). Stereo pairs are the left and right images
in sorted name order. The output files are OpenCV FileStorage YAML (see
:func:`eyehand.vision.calibration.camera.save_calibration`), readable by ``cv2.FileStorage``.

Hand-eye pose files (see :func:`eyehand.vision.calibration.hand_eye.load_poses`): camodocal's
``TransformPairsOutput.yml`` (``T1_i`` the flange pose in the base ``X_AE_i``, ``T2_i`` the target pose in the
camera ``X_CK_i``; give the same file to both options), an OpenCV FileStorage file with a ``poses`` sequence of 4x4
matrices, or plain YAML/JSON holding a list of 4x4 matrices (or ``{poses: [...]}``). Robot poses are ``X_AE``
(flange in base), target poses ``X_CK`` (board or marker in camera), one per station, in the same order. Eye-in-hand
writes ``X_EC`` (camera on the flange); eye-to-hand writes ``X_AC`` (camera in the base frame, the board on the flange).
Poses that do not close the chain (:func:`eyehand.vision.calibration.hand_eye.diagnose_closure`) are an error naming the
likely cause, unless ``--keep-unclosed``.

Bad input prints ``eyehand: error: <option>: <message>`` to stderr and returns exit code 2.
"""

from __future__ import annotations

import argparse
import glob
import re
import sys
from pathlib import Path

import numpy as np

from eyehand.vision.calibration.camera import CalibrationError, calibrate_camera, save_calibration, stereo_calibrate
from eyehand.vision.calibration.hand_eye import (
    MAX_SPREAD_DEG,
    MAX_SPREAD_RATIO,
    SETUPS,
    calibrate_hand_eye_tsai,
    load_poses,
)
from eyehand.vision.features.chessboard import (
    BoardDetections,
    chessboard_object_points,
    find_boards_in_files,
    parse_pattern_size,
)

MIN_VIEWS = 3

# The options named by the prefixes of eyehand.vision's error messages.
_STEREO_FIELDS = {"image_points_left": "--left", "image_points_right": "--right"}
_HAND_EYE_FIELDS = {"X_AE": "--robot-poses", "X_CK": "--target-poses", "setup": "--setup"}

HAND_EYE_EPILOG = f"""\
pose files (4x4 rigid transforms, one per station, the same stations in the same order in both):
  --robot-poses    X_AE, the flange (end effector) E in the robot base A: p_A = X_AE p_E, what robot
                   controllers report and OpenCV's gripper2base; not its inverse X_EA
  --target-poses   X_CK, the target K (board or marker) in the camera C: p_C = X_CK p_K, as solvePnP's
                   rvec/tvec and OpenCV's target2cam; not its inverse X_KC
  layouts: camodocal's TransformPairsOutput.yml (T1_i = X_AE_i, T2_i = X_CK_i: give the same file to
  both options), an OpenCV FileStorage file with a 'poses' sequence of 4x4 matrices, or plain YAML/JSON
  holding a list of 4x4 matrices or {{poses: [...]}}
  units: translations in any one length unit, the same in both files (e.g. metres, with the board's
  square size in metres); the output's translations are in that unit

setups (eye_in_hand and eye_to_hand are accepted too):
  eye-in-hand   camera on the flange, target fixed in the cell; writes X_EC, the camera in the flange
                frame (p_E = X_EC p_C), and X_AK, the target in the base frame
  eye-to-hand   camera fixed in the cell, target on the flange; writes X_AC, the camera in the base
                frame (p_A = X_AC p_C), and X_EK, the target in the flange frame

output (OpenCV FileStorage YAML): calibration_type hand_eye, setup, method tsai-lenz, X_EC or X_AC,
X_AK or X_EK, spread_translation, spread_rotation_deg, n (stations)

chain closure (printed, and spread_* in the file): with a good X, the fixed pose computed from each
station, X_AK_i = X_AE_i X_EC X_CK_i eye-in-hand or X_EK_i = inv(X_AE_i) X_AC X_CK_i eye-to-hand,
is the same at every station. The spread is the RMS distance of its translations from their mean (pose
units) and the RMS angle of its rotations from their mean rotation (deg): the data's noise plus the
error of X, with no ground truth needed. Beyond {100 * MAX_SPREAD_RATIO:g}% of the mean camera-target distance or \
{MAX_SPREAD_DEG:g} deg
the poses do not close: the command then writes nothing and exits with code 2, naming the likely cause
(the other setup, the robot or the target poses inverted, mixed length units) and the spread of the
reading that closes; --keep-unclosed writes the result anyway.
"""


class CliError(Exception):
    """Bad command-line input: ``field`` is the option at fault."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field, self.message = field, message


def plain_text(text: str) -> str:
    """reStructuredText as help text: ``:func:`~a.b.c``` -> ``c``, ``:mod:`a.b``` -> ``a.b``, double backticks
    dropped."""
    text = re.sub(r":(?:func|mod|class|meth|attr|data):`~[\w.]*?(\w+)`", r"\1", text)
    text = re.sub(r":(?:func|mod|class|meth|attr|data):`([^`]+)`", r"\1", text)
    return text.replace("``", "")


def _fail(error: CliError) -> int:
    print(f"eyehand: error: {error.field}: {error.message}", file=sys.stderr)
    return 2


def _split_field(message: str, fields: dict[str, str], default: str) -> tuple[str, str]:
    """(option, message without its prefix) for an error message of eyehand.vision starting ``<field>: ``."""
    field, sep, rest = message.partition(": ")
    return (fields[field], rest) if sep and field in fields else (default, message)


def _board(args) -> tuple[tuple[int, int], float]:
    try:
        pattern = parse_pattern_size(args.board)
    except ValueError as exc:
        raise CliError("--board", str(exc)) from None
    if not args.square > 0:
        raise CliError("--square", f"must be > 0, got {args.square}")
    return pattern, float(args.square)


def _detect(option: str, pattern_glob: str, pattern) -> BoardDetections:
    paths = sorted(glob.glob(pattern_glob))
    if not paths:
        raise CliError(option, f"no files match {pattern_glob!r}")
    try:
        found = find_boards_in_files(paths, pattern)
    except ValueError as exc:
        raise CliError(option, str(exc)) from None
    if found.image_size is None:
        raise CliError(option, f"none of the {len(paths)} files matching {pattern_glob!r} is a readable image")
    return found


def _unused(found: BoardDetections) -> str:
    """The files not used, by reason: "not readable as images: a; board not found in: b" (empty lists left out)."""
    parts = [(label, [p.name for p in paths]) for label, paths in (("not readable as images", found.unreadable),
                                                                   ("board not found in", found.not_found))]
    return "; ".join(f"{label}: {', '.join(names)}" for label, names in parts if names)


def _need_views(option: str, found: BoardDetections, pattern) -> None:
    n = sum(c is not None for c in found.corners)
    if n < MIN_VIEWS:
        unused = _unused(found)
        raise CliError(option, f"the {pattern[0]}x{pattern[1]} board was found in only {n} of {len(found.paths)} "
                               f"files (need >= {MIN_VIEWS})" + (f"; {unused}" if unused else ""))


def _save(args, result) -> Path:
    try:
        return save_calibration(args.out, result)
    except (CalibrationError, OSError) as exc:
        raise CliError("--out", str(exc)) from None


def _fmt(v) -> str:
    return np.array2string(np.asarray(v), precision=6, suppress_small=True, separator=", ")


def cmd_camera(args: argparse.Namespace) -> int:
    """``calibrate camera``: Zhang's method on the board views found in ``--images``. Returns the exit code."""
    try:
        pattern, square = _board(args)
        found = _detect("--images", args.images, pattern)
        _need_views("--images", found, pattern)
        used = [c for c in found.corners if c is not None]
        obj = chessboard_object_points(pattern, square)
        try:
            result = calibrate_camera([obj] * len(used), used, found.image_size)
        except CalibrationError as exc:
            raise CliError("--images", str(exc)) from None
        out = _save(args, result)
    except CliError as exc:
        return _fail(exc)
    unused = _unused(found)
    print(f"camera: {len(used)} of {len(found.paths)} files used" + (f" ({unused})" if unused else ""))
    print(f"  fx {result.fx:.3f}  fy {result.fy:.3f}  cx {result.cx:.3f}  cy {result.cy:.3f} px;  "
          f"q1 {result.dist[0]:.6f}  q2 {result.dist[1]:.6f};  rms {result.rms_px:.4f} px")
    print(f"wrote {out}")
    return 0


def cmd_stereo(args: argparse.Namespace) -> int:
    """``calibrate stereo``: each camera alone, then the pair on the views where both found the board."""
    try:
        pattern, square = _board(args)
        left = _detect("--left", args.left, pattern)
        right = _detect("--right", args.right, pattern)
        if len(left.paths) != len(right.paths):
            raise CliError("--right", f"{len(right.paths)} images but --left has {len(left.paths)}: pairs are matched "
                                      "in sorted name order")
        (wl, hl), (wr, hr) = left.image_size, right.image_size
        if (wl, hl) != (wr, hr):
            raise CliError("--right", f"images are {wr}x{hr} but the left ones {wl}x{hl}")
        _need_views("--left", left, pattern)
        _need_views("--right", right, pattern)
        both = [i for i, (a, b) in enumerate(zip(left.corners, right.corners, strict=True))
                if a is not None and b is not None]
        if len(both) < MIN_VIEWS:
            raise CliError("--left", f"the board was found in both images of only {len(both)} pairs "
                                     f"(need >= {MIN_VIEWS})")
        obj = chessboard_object_points(pattern, square)
        mono = {}
        for option, found in (("--left", left), ("--right", right)):
            used = [c for c in found.corners if c is not None]
            try:
                mono[option] = calibrate_camera([obj] * len(used), used, left.image_size)
            except CalibrationError as exc:
                raise CliError(option, str(exc)) from None
        try:
            result = stereo_calibrate([obj] * len(both), [left.corners[i] for i in both],
                                      [right.corners[i] for i in both], left.image_size, left=mono["--left"],
                                      right=mono["--right"], fix_intrinsics=not args.refine_intrinsics)
        except CalibrationError as exc:
            raise CliError(*_split_field(str(exc), _STEREO_FIELDS, "--left")) from None
        out = _save(args, result)
    except CliError as exc:
        return _fail(exc)
    print(f"stereo: {len(both)} of {len(left.paths)} pairs used; left rms {mono['--left'].rms_px:.4f} px, "
          f"right rms {mono['--right'].rms_px:.4f} px alone")
    print(f"  baseline {result.baseline:.6g} (square units x {square:g});  stereo rms {result.rms_px:.4f} px")
    print(f"  R (p_R = R p_L + T) = {_fmt(result.R)}")
    print(f"  T = {_fmt(result.T)}")
    print(f"wrote {out}")
    return 0


def cmd_hand_eye(args: argparse.Namespace) -> int:
    """``calibrate hand-eye``: AX = XB by Tsai-Lenz from robot flange poses and target poses."""
    try:
        setup = args.setup.replace("_", "-")
        if setup not in SETUPS:
            raise CliError("--setup", f"must be one of {', '.join(SETUPS)} (or eye_in_hand, eye_to_hand), "
                                      f"got {args.setup!r}")
        poses = {}
        for option, role in (("--robot-poses", "robot"), ("--target-poses", "target")):
            try:
                poses[option] = load_poses(getattr(args, option[2:].replace("-", "_")), role=role)
            except CalibrationError as exc:
                raise CliError(option, str(exc)) from None
        X_AE, X_CK = poses["--robot-poses"], poses["--target-poses"]
        if len(X_AE) != len(X_CK):
            raise CliError("--target-poses", f"{len(X_CK)} poses but --robot-poses has {len(X_AE)}")
        try:
            result = calibrate_hand_eye_tsai(X_AE, X_CK, setup=setup, pairs=args.pairs,
                                             check_closure=not args.keep_unclosed)
        except CalibrationError as exc:
            raise CliError(*_split_field(str(exc), _HAND_EYE_FIELDS, "--robot-poses")) from None
        out = _save(args, result)
    except CliError as exc:
        return _fail(exc)
    print(f"hand-eye ({setup}, Tsai-Lenz, {len(X_AE)} stations): {result.name} =")
    print(f"  {_fmt(result.X)}")
    print(f"  chain closure of {result.fixed_name}: translation spread {result.spread_translation:.6g} "
          f"(pose units, RMS), rotation spread {result.spread_rotation_deg:.4f} deg (RMS)")
    print(f"wrote {out}")
    return 0


def add_calibrate_parser(subparsers) -> argparse.ArgumentParser:
    """Registers ``calibrate camera|stereo|hand-eye`` on an argparse sub-parsers object.

    Each subcommand sets ``func``, which takes the parsed namespace and returns the exit code (0, or 2 after
    printing ``eyehand: error: <option>: <message>`` for bad input). Help texts are plain text (the module
    docstring through :func:`plain_text`).

    Args:
        subparsers: the object returned by ``parser.add_subparsers(...)``.

    Returns:
        The ``calibrate`` parser.
    """
    raw = argparse.RawDescriptionHelpFormatter
    summary, _, details = plain_text(__doc__).partition("\n\n")
    calibrate = subparsers.add_parser("calibrate", help="camera, stereo and hand-eye calibration from real data",
                                      description=summary, epilog=details, formatter_class=raw)
    sub = calibrate.add_subparsers(dest="calibrate", required=True)

    def board_options(p):
        p.add_argument("--board", default="9x6", help="inner corners, columns x rows (default 9x6)")
        p.add_argument("--square", type=float, default=1.0,
                       help="side of a board square, in the length unit of the output translations (default 1)")
        p.add_argument("--out", required=True, help="output OpenCV YAML file")

    camera = sub.add_parser("camera", help="intrinsics and radial distortion (Zhang) from chessboard photos",
                            description="Intrinsics and radial distortion q1, q2 (Zhang's method) from photos of a "
                                        "chessboard; files that are not images or do not show the board are "
                                        "skipped and listed.")
    camera.add_argument("--images", required=True, help="glob of the board images, e.g. 'calib/left*.jpg'")
    board_options(camera)
    camera.set_defaults(func=cmd_camera)

    stereo = sub.add_parser("stereo", help="both cameras and the pose of the right camera in the left",
                            description="Both cameras alone, then the pose of the right camera in the left from "
                                        "the pairs where both see the board. Left and right must be two cameras "
                                        "some distance apart: a baseline that moves the board by less than 1 px "
                                        "between them is an error.")
    stereo.add_argument("--left", required=True, help="glob of the left images")
    stereo.add_argument("--right", required=True, help="glob of the right images (paired in sorted name order)")
    board_options(stereo)
    stereo.add_argument("--refine-intrinsics", action="store_true",
                        help="refine both cameras' intrinsics in the joint fit (default: fixed, as "
                             "CALIB_FIX_INTRINSIC)")
    stereo.set_defaults(func=cmd_stereo)

    hand_eye = sub.add_parser("hand-eye", help="AX = XB (Tsai-Lenz) from robot and target poses",
                              description="Hand-eye calibration by AX = XB (Tsai-Lenz) from the robot's flange\n"
                                          "poses and the target's poses in the camera at n >= 3 stations.",
                              epilog=HAND_EYE_EPILOG, formatter_class=raw)
    hand_eye.add_argument("--robot-poses", required=True, help="file of flange poses in the base, X_AE (see below)")
    hand_eye.add_argument("--target-poses", required=True, help="file of target poses in the camera, X_CK")
    hand_eye.add_argument("--setup", required=True, metavar="{eye-in-hand,eye-to-hand}",
                          help="eye-in-hand (writes X_EC) or eye-to-hand (writes X_AC)")
    hand_eye.add_argument("--pairs", choices=("all", "consecutive"), default="all",
                          help="station pairs used as motions (default all, as OpenCV)")
    hand_eye.add_argument("--keep-unclosed", action="store_true",
                          help="write the result even when the poses do not close the chain (see below)")
    hand_eye.add_argument("--out", required=True, help="output OpenCV YAML file")
    hand_eye.set_defaults(func=cmd_hand_eye)
    return calibrate

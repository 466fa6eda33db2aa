"""``eyehand calibrate``: camera, stereo and hand-eye calibration from real data, written as OpenCV YAML.

    eyehand calibrate camera   --images GLOB --board 9x6 --square S --out FILE.yaml
    eyehand calibrate stereo   --left GLOB --right GLOB --board 9x6 --square S --out FILE.yaml
    eyehand calibrate hand-eye --robot-poses FILE --target-poses FILE --setup eye-in-hand|eye-to-hand --out FILE.yaml

``--board`` counts inner corners (columns x rows, OpenCV's patternSize); ``--square`` is the side of a square in
the length unit you want translations in (default 1: board squares). Stereo pairs are the left and right images
in sorted name order. The output files are OpenCV FileStorage YAML (see
:func:`eyehand.vision.calibration.save_calibration`), readable by ``cv2.FileStorage``.

Hand-eye pose files (see :func:`eyehand.vision.hand_eye.load_poses`): camodocal's ``TransformPairsOutput.yml``
(``T1_i`` the flange pose in the base ``X_AE_i``, ``T2_i`` the target pose in the camera ``X_CK_i``; give the
same file to both options), an OpenCV FileStorage file with a ``poses`` sequence of 4x4 matrices, or plain
YAML/JSON holding a list of 4x4 matrices (or ``{poses: [...]}``). Robot poses are ``X_AE`` (flange in base),
target poses ``X_CK`` (board or marker in camera), one per station, in the same order. Eye-in-hand writes
``X_EC`` (camera on the flange); eye-to-hand writes ``X_AC`` (camera in the base frame, the board on the flange).

Bad input prints ``eyehand: error: <option>: <message>`` to stderr and returns exit code 2.
"""

from __future__ import annotations

import argparse
import glob
import sys
from pathlib import Path

import numpy as np

from eyehand.vision.calibration import CalibrationError, calibrate_camera, save_calibration, stereo_calibrate
from eyehand.vision.chessboard import chessboard_object_points, detect_in_files, parse_pattern_size
from eyehand.vision.hand_eye import SETUPS, calibrate_hand_eye_tsai, load_poses

MIN_VIEWS = 3


class CliError(Exception):
    """Bad command-line input: ``field`` is the option at fault."""

    def __init__(self, field: str, message: str):
        super().__init__(f"{field}: {message}")
        self.field, self.message = field, message


def _fail(error: CliError) -> int:
    print(f"eyehand: error: {error.field}: {error.message}", file=sys.stderr)
    return 2


def _board(args) -> tuple[tuple[int, int], float]:
    try:
        pattern = parse_pattern_size(args.board)
    except ValueError as exc:
        raise CliError("--board", str(exc)) from None
    if not args.square > 0:
        raise CliError("--square", f"must be > 0, got {args.square}")
    return pattern, float(args.square)


def _detect(option: str, pattern_glob: str, pattern) -> tuple[list[Path], list, tuple[int, int]]:
    paths = sorted(glob.glob(pattern_glob))
    if not paths:
        raise CliError(option, f"no files match {pattern_glob!r}")
    try:
        paths, corners, size = detect_in_files(paths, pattern)
    except ValueError as exc:
        raise CliError(option, str(exc)) from None
    if size is None:
        raise CliError(option, f"none of the {len(paths)} files matching {pattern_glob!r} is a readable image")
    return paths, corners, size


def _need_views(option: str, paths, corners, pattern) -> None:
    found = sum(c is not None for c in corners)
    if found < MIN_VIEWS:
        missing = ", ".join(p.name for p, c in zip(paths, corners, strict=True) if c is None)
        raise CliError(option, f"the {pattern[0]}x{pattern[1]} board was found in only {found} of {len(paths)} "
                               f"images (need >= {MIN_VIEWS}); not found in: {missing}")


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
        paths, corners, size = _detect("--images", args.images, pattern)
        _need_views("--images", paths, corners, pattern)
        used = [c for c in corners if c is not None]
        obj = chessboard_object_points(pattern, square)
        try:
            result = calibrate_camera([obj] * len(used), used, size)
        except CalibrationError as exc:
            raise CliError("--images", str(exc)) from None
        out = _save(args, result)
    except CliError as exc:
        return _fail(exc)
    skipped = [p.name for p, c in zip(paths, corners, strict=True) if c is None]
    print(f"camera: {len(used)} of {len(paths)} images used" + (f" (board not found in {', '.join(skipped)})"
                                                               if skipped else ""))
    print(f"  fx {result.fx:.3f}  fy {result.fy:.3f}  cx {result.cx:.3f}  cy {result.cy:.3f} px;  "
          f"q1 {result.dist[0]:.6f}  q2 {result.dist[1]:.6f};  rms {result.rms_px:.4f} px")
    print(f"wrote {out}")
    return 0


def cmd_stereo(args: argparse.Namespace) -> int:
    """``calibrate stereo``: each camera alone, then the pair on the views where both found the board."""
    try:
        pattern, square = _board(args)
        paths_l, corners_l, size_l = _detect("--left", args.left, pattern)
        paths_r, corners_r, size_r = _detect("--right", args.right, pattern)
        if len(paths_l) != len(paths_r):
            raise CliError("--right", f"{len(paths_r)} images but --left has {len(paths_l)}: pairs are matched in "
                                      "sorted name order")
        if size_l != size_r:
            raise CliError("--right", f"images are {size_r[0]}x{size_r[1]} but the left ones {size_l[0]}x{size_l[1]}")
        _need_views("--left", paths_l, corners_l, pattern)
        _need_views("--right", paths_r, corners_r, pattern)
        both = [i for i, (a, b) in enumerate(zip(corners_l, corners_r, strict=True)) if a is not None and b is not None]
        if len(both) < MIN_VIEWS:
            raise CliError("--left", f"the board was found in both images of only {len(both)} pairs "
                                     f"(need >= {MIN_VIEWS})")
        obj = chessboard_object_points(pattern, square)
        mono = {}
        for option, corners in (("--left", corners_l), ("--right", corners_r)):
            used = [c for c in corners if c is not None]
            try:
                mono[option] = calibrate_camera([obj] * len(used), used, size_l)
            except CalibrationError as exc:
                raise CliError(option, str(exc)) from None
        try:
            result = stereo_calibrate([obj] * len(both), [corners_l[i] for i in both], [corners_r[i] for i in both],
                                      size_l, left=mono["--left"], right=mono["--right"],
                                      fix_intrinsics=not args.refine_intrinsics)
        except CalibrationError as exc:
            raise CliError("--left", str(exc)) from None
        out = _save(args, result)
    except CliError as exc:
        return _fail(exc)
    print(f"stereo: {len(both)} of {len(paths_l)} pairs used; left rms {mono['--left'].rms_px:.4f} px, "
          f"right rms {mono['--right'].rms_px:.4f} px alone")
    print(f"  baseline {result.baseline:.6g} (square units x {square:g});  stereo rms {result.rms_px:.4f} px")
    print(f"  R (p_R = R p_L + T) = {_fmt(result.R)}")
    print(f"  T = {_fmt(result.T)}")
    print(f"wrote {out}")
    return 0


def cmd_hand_eye(args: argparse.Namespace) -> int:
    """``calibrate hand-eye``: AX = XB by Tsai-Lenz from robot flange poses and target poses."""
    try:
        if args.setup not in SETUPS:
            raise CliError("--setup", f"must be one of {', '.join(SETUPS)}, got {args.setup!r}")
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
            result = calibrate_hand_eye_tsai(X_AE, X_CK, setup=args.setup, pairs=args.pairs)
        except CalibrationError as exc:
            message = str(exc)
            field = "--target-poses" if message.startswith("X_CK") else "--robot-poses"
            for prefix in ("X_AE: ", "X_CK: "):
                message = message.removeprefix(prefix)  # the option already names the argument
            raise CliError(field, message) from None
        out = _save(args, result)
    except CliError as exc:
        return _fail(exc)
    print(f"hand-eye ({args.setup}, Tsai-Lenz, {len(X_AE)} stations): {result.name} =")
    print(f"  {_fmt(result.X)}")
    print(f"  chain closure of {result.fixed_name}: translation spread {result.spread_translation:.6g} "
          f"(pose units, RMS), rotation spread {result.spread_rotation_deg:.4f} deg (RMS)")
    print(f"wrote {out}")
    return 0


def add_calibrate_parser(subparsers) -> argparse.ArgumentParser:
    """Registers ``calibrate camera|stereo|hand-eye`` on an argparse sub-parsers object.

    Each subcommand sets ``func``, which takes the parsed namespace and returns the exit code (0, or 2 after
    printing ``eyehand: error: <option>: <message>`` for bad input).

    Args:
        subparsers: the object returned by ``parser.add_subparsers(...)``.

    Returns:
        The ``calibrate`` parser.
    """
    calibrate = subparsers.add_parser("calibrate", help="camera, stereo and hand-eye calibration from real data",
                                      description=__doc__.splitlines()[0])
    sub = calibrate.add_subparsers(dest="calibrate", required=True)

    def board_options(p):
        p.add_argument("--board", default="9x6", help="inner corners, columns x rows (default 9x6)")
        p.add_argument("--square", type=float, default=1.0,
                       help="side of a board square, in the length unit of the output translations (default 1)")
        p.add_argument("--out", required=True, help="output OpenCV YAML file")

    camera = sub.add_parser("camera", help="intrinsics and radial distortion (Zhang) from chessboard photos")
    camera.add_argument("--images", required=True, help="glob of the board images, e.g. 'calib/left*.jpg'")
    board_options(camera)
    camera.set_defaults(func=cmd_camera)

    stereo = sub.add_parser("stereo", help="both cameras and the pose of the right camera in the left")
    stereo.add_argument("--left", required=True, help="glob of the left images")
    stereo.add_argument("--right", required=True, help="glob of the right images (paired in sorted name order)")
    board_options(stereo)
    stereo.add_argument("--refine-intrinsics", action="store_true",
                        help="refine both cameras' intrinsics in the joint fit (default: fixed, as "
                             "CALIB_FIX_INTRINSIC)")
    stereo.set_defaults(func=cmd_stereo)

    hand_eye = sub.add_parser("hand-eye", help="AX = XB (Tsai-Lenz) from robot and target poses")
    hand_eye.add_argument("--robot-poses", required=True, help="file of flange poses X_AE (4x4, one per station)")
    hand_eye.add_argument("--target-poses", required=True, help="file of target poses in the camera X_CK")
    hand_eye.add_argument("--setup", required=True, help="eye-in-hand (writes X_EC) or eye-to-hand (writes X_AC)")
    hand_eye.add_argument("--pairs", choices=("all", "consecutive"), default="all",
                          help="station pairs used as motions (default all, as OpenCV)")
    hand_eye.add_argument("--out", required=True, help="output OpenCV YAML file")
    hand_eye.set_defaults(func=cmd_hand_eye)
    return calibrate

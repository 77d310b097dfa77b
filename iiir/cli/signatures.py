"""Borangiu et al.'s signature analysis: ``iiir signature train|recognize``."""

from __future__ import annotations

import argparse

from iiir.cli.common import (
    EXIT_OK,
    InputError,
    Parser,
    emit,
)


def _cmd_signature_train(args: argparse.Namespace) -> int:
    from iiir.signatures import blobs as sig_blobs
    from iiir.signatures import model as sig_model

    files = sig_blobs.read_training_images(args.folder)
    images = {name: [sig_blobs.read_image(p) for p in paths] for name, paths in files.items()}
    for name, paths in files.items():
        for p, img in zip(paths, images[name], strict=True):
            try:
                sig_blobs.blob_from_image(img, descriptors=False)
            except ValueError as exc:
                raise InputError(f"{p}: {exc}") from None
    if len(images) < 2:
        raise InputError("training needs at least two objects, to calibrate what is void")
    model = sig_model.train(images, target_void=args.target_void)
    model.save(args.out)
    emit(model.summary() | {"model": str(args.out)}, None)
    return EXIT_OK


def _cmd_signature_recognize(args: argparse.Namespace) -> int:
    from iiir.signatures import blobs as sig_blobs
    from iiir.signatures import model as sig_model
    from iiir.signatures import paper as sig_paper

    if args.method != "paper" and (args.tolerance is not None or args.verification is not None):
        raise InputError("--tolerance and --verification apply to --method paper")
    if args.tolerance is not None and not args.tolerance >= 0:
        raise InputError(f"--tolerance must be a share >= 0, got {args.tolerance}")
    verification = (
        sig_paper.DEFAULT_VERIFICATION if args.verification is None else args.verification
    )
    if not 0.0 <= verification <= 100.0:
        raise InputError(f"--verification must be 0 to 100, got {verification}")
    model = sig_model.SignatureModel.load(args.model)
    out = []
    for path in args.images:
        try:
            rec = model.recognize(
                sig_blobs.read_image(path), args.method, args.tolerance, verification
            )
        except ValueError as exc:
            text = str(exc)
            raise InputError(text if path in text else f"{path}: {text}") from None
        out.append(rec.to_dict(path))
    emit(out, None)
    return EXIT_OK


#: The commands this module adds (the parser builds only these for one of them).
COMMANDS = ("signature",)


def add_commands(sub) -> None:
    from iiir.signatures.model import RECOGNIZERS

    p = sub.add_parser(
        "signature",
        help="train and recognize parts by shape signatures (Borangiu et al., section 6)",
        description="Signature analysis (Borangiu et al.): train on silhouettes, recognize "
        "parts by name or void.",
    )
    ssub = p.add_subparsers(dest="action", metavar="ACTION", parser_class=Parser)
    ssub.required = True
    q = ssub.add_parser(
        "train",
        help="train a model from a folder of silhouettes",
        description="Train both recognizers on DIR (one sub-folder per object, or images "
        "named CLASS-N.png) and calibrate what is void by leave-one-out; write MODEL.json.",
    )
    q.add_argument("folder", metavar="DIR")
    q.add_argument("--out", metavar="MODEL.json", required=True, help="the model file")
    q.add_argument(
        "--target-void",
        type=float,
        default=None,
        help="share of unknown objects the calibration returns void (default 0.92)",
    )
    q.set_defaults(func=_cmd_signature_train)
    q = ssub.add_parser(
        "recognize",
        help="recognize the part in each image",
        description="Recognize the largest blob of each image: JSON with image, name (null: "
        "void), class, score and, for the paper's method, in_tolerance_percent.",
    )
    q.add_argument("model", metavar="MODEL.json")
    q.add_argument("images", metavar="IMAGE", nargs="+")
    q.add_argument("--method", choices=RECOGNIZERS, default="improved")
    q.add_argument(
        "--tolerance", type=float, help="paper: ruler tolerance, a share of the trained value"
    )
    q.add_argument(
        "--verification", type=float, help="paper: percentage of rulers in range (default 95)"
    )
    q.set_defaults(func=_cmd_signature_recognize)

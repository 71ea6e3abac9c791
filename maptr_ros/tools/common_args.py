"""Command-line pieces the ``maptr-*`` tools share: the parser, the node's arguments, the default
output path next to a bag."""

from __future__ import annotations

import argparse


def tool_parser(prog: str, doc: str) -> argparse.ArgumentParser:
    """A parser named ``prog`` described by the first paragraph of ``doc`` (the tool's docstring)."""
    return argparse.ArgumentParser(prog=prog, description=doc.split("\n\n")[0])


class _NodeParamShorthand(argparse.Action):
    """``--backend X`` = ``--node-param backend:=X`` (appended to ``node_params`` in order)."""

    def __call__(self, parser, namespace, values, option_string=None):
        items = list(getattr(namespace, "node_params", None) or [])
        items.append(f"{self.const}:={values}")
        namespace.node_params = items


def add_node_args(p: argparse.ArgumentParser, domain_help: str) -> None:
    """``--model-file``, ``--node-param NAME:=VALUE`` (repeatable, into ``node_params``),
    ``--backend`` / ``--precision`` (shorthands for those node parameters) and ``--domain-id``
    (help: ``domain_help``): what the tools that run ``map_node`` pass on to it."""
    from maptr_ros.engines.names import BACKENDS, PRECISIONS

    p.add_argument("--model-file", default=None, help="model file (default: shipped weights)")
    for name, choices in (("BACKEND", BACKENDS), ("PRECISION", PRECISIONS)):
        p.add_argument(
            f"--{name.lower()}",
            action=_NodeParamShorthand,
            const=name.lower(),
            default=argparse.SUPPRESS,
            choices=choices,
            metavar=name,
            help=f"= --node-param {name.lower()}:=VALUE ({' | '.join(choices)})",
        )
    p.add_argument(
        "--node-param",
        dest="node_params",
        action="append",
        default=[],
        metavar="NAME:=VALUE",
        help="extra node parameter (repeatable)",
    )
    p.add_argument("--domain-id", type=int, default=None, help=domain_help)


def beside(bag, suffix: str) -> str:
    """The default output path of a tool reading ``bag``: ``<bag>_<suffix>`` (a trailing / dropped)."""
    return f"{str(bag).rstrip('/')}_{suffix}"


def take_out_folder(p: argparse.ArgumentParser, a: argparse.Namespace, names_attr: str) -> str:
    """The optional positional ``out`` of a converter; ``--<names> A B OUT`` swallows it into the
    name list, so there the last word is the output folder. Missing: a usage error."""
    names = getattr(a, names_attr)
    if a.out is None and names:
        a.out = names.pop()
    if a.out is None:
        p.error("the output folder OUT is required")
    return a.out

"""``python -m legible_nav bag info BAG`` and ``bag recover BAG [-o OUT]``."""

from __future__ import annotations

import argparse
from pathlib import Path
import sys

from legible_nav.recording.bag_errors import BagError
from legible_nav.recording.bag_reader import read_bag
from legible_nav.recording.bag_recovery import recover_bag


def add_arguments(parser: argparse.ArgumentParser) -> None:
    """Arguments of ``bag``: the subcommands ``info`` and ``recover``."""
    sub = parser.add_subparsers(dest='bag_command', metavar='{info,recover}', required=True)
    info = sub.add_parser('info', help='topics, types and message counts of a bag')
    info.add_argument('bag', type=Path)
    recover = sub.add_parser('recover', help="rebuild a killed recorder's bag into a new one")
    recover.add_argument('bag', type=Path)
    recover.add_argument('-o', '--output', type=Path, default=None,
                         help='new bag directory (default: BAG_recovered)')


def print_info(path: Path) -> None:
    """Print the topics, types and message counts of a bag, and what could not be read."""
    contents = read_bag(path)
    duration = max(0, contents.end_time_ns - contents.start_time_ns) / 1e9
    print(f'{path}: {sum(t.message_count for t in contents.topics.values())} messages, '
          f'{duration:.3f} s')
    for name, topic in sorted(contents.topics.items()):
        flag = '  (undecodable)' if name in contents.undecodable else ''
        print(f'  {name}  {topic.msgtype}  {topic.message_count}{flag}')
    for note in contents.warnings:
        print(f'  warning: {note}')


def print_recovery(bag: Path, output: Path | None) -> None:
    """Recover a killed recorder's bag and print what was salvaged."""
    result = recover_bag(bag, output)
    total = sum(result.counts.values())
    print(f'recovered {total} messages into {result.output} '
          f'({result.discarded_bytes} trailing bytes of a torn chunk discarded)')
    for topic, count in sorted(result.counts.items()):
        print(f'  {topic}  {count}')


def run(args: argparse.Namespace) -> int:
    """Run ``bag info`` or ``bag recover``; 1 (with the reason on stderr) if the bag fails."""
    try:
        if args.bag_command == 'info':
            print_info(args.bag)
        else:
            print_recovery(args.bag, args.output)
    except BagError as err:
        print(f'error: {err}', file=sys.stderr)
        return 1
    return 0

"""The command-line tools' shared argparse types and one-line parsers (rukf_ros.command_line.arguments): what a
bad value and a usage error read like, in the words docs/experiment.md and the tools' tests rely on."""
import argparse

import pytest

from rukf_ros.command_line.arguments import (
    OneLineParser,
    PlainOneLineParser,
    non_negative_float,
    non_negative_int,
    positive_float,
    positive_int,
)


@pytest.mark.parametrize('kind, text, value', [
    (positive_float, '2.5', 2.5), (positive_float, '1e-9', 1e-9), (non_negative_float, '0', 0.0),
    (positive_int, '1', 1), (non_negative_int, '0', 0), (non_negative_int, ' 7 ', 7)])
def test_good_values_are_converted(kind, text, value):
    assert kind(text) == value and type(kind(text)) is type(value)


@pytest.mark.parametrize('kind, text, message', [
    (positive_float, 'x', "not a number: 'x'"),
    (positive_float, '0', "must be a finite number > 0, got '0'"),
    (positive_float, 'inf', "must be a finite number > 0, got 'inf'"),
    (non_negative_float, '-1', "must be a finite number >= 0, got '-1'"),
    (non_negative_float, 'nan', "must be a finite number >= 0, got 'nan'"),
    (positive_int, '1.5', "not an integer: '1.5'"),
    (positive_int, '0', "must be an integer >= 1, got '0'"),
    (non_negative_int, '-3', "must be an integer >= 0, got '-3'")])
def test_bad_values_say_why(kind, text, message):
    with pytest.raises(argparse.ArgumentTypeError) as refused:
        kind(text)
    assert str(refused.value) == message


def _usage_error(parser_class, argv, capsys):
    parser = parser_class(prog='tool')
    sub = parser.add_subparsers(dest='command', required=True)
    sub.add_parser('run').add_argument('--horizon', type=positive_int)
    with pytest.raises(SystemExit) as exited:
        parser.parse_args(argv)
    return exited.value.code, capsys.readouterr().err


def test_a_usage_error_is_one_line_with_the_hint(capsys):
    # a subcommand's error too (its parser is of the same class); a message over lines is folded onto one
    assert _usage_error(OneLineParser, ['run', '--horizon', '0'], capsys) == (
        2, "tool run: argument --horizon: must be an integer >= 1, got '0' (see --help)\n")
    assert _usage_error(OneLineParser, ['run', 'a\n  b'], capsys) == (
        2, 'tool: unrecognized arguments: a b (see --help)\n')


def test_the_plain_parser_keeps_argparse_words(capsys):
    assert _usage_error(PlainOneLineParser, ['run', '--horizon', '0'], capsys) == (
        2, "tool run: error: argument --horizon: must be an integer >= 1, got '0'\n")

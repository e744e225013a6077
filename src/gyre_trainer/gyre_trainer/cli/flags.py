"""Command-line flags generated from config dataclasses, and config files.

Every field of a dataclass becomes `--field-name` with the field's type, its default and its
docstring (the string literal under the field, as in TD3Config) as help, so `gyre train
--help` shows every hyperparameter with its default. A config file (YAML or TOML) gives
values by field name; flags given on the command line override it.
"""
from __future__ import annotations

import argparse
import ast
import dataclasses
import functools
import inspect
import pathlib
import textwrap
import tomllib
from typing import Any, Iterable


@functools.lru_cache(maxsize=None)
def field_docs(cls: type) -> dict[str, str]:
    """Docstrings of a dataclass's fields (the string literal after each field)."""
    tree = ast.parse(textwrap.dedent(inspect.getsource(cls)))
    body = tree.body[0].body
    docs = {}
    for node, after in zip(body, body[1:]):
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name) and \
                isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant) and \
                isinstance(after.value.value, str):
            docs[node.target.id] = ' '.join(after.value.value.split())
    return docs


def flag(name: str) -> str:
    return '--' + name.replace('_', '-')


def add_dataclass_flags(parser: argparse.ArgumentParser, cls: type,
                        skip: Iterable[str] = (), aliases: dict[str, str] | None = None,
                        title: str | None = None) -> list[str]:
    """One flag per field of cls (default None: 'not given', so a config file can fill
    it); returns the field names added."""
    group = parser.add_argument_group(title or f'{cls.__name__} (defaults from the dataclass)')
    docs = field_docs(cls)
    aliases = aliases or {}
    added = []
    for f in dataclasses.fields(cls):
        if f.name in skip:
            continue
        names = [flag(f.name)] + ([aliases[f.name]] if f.name in aliases else [])
        # the dataclass default, not argparse's None ('not given'); '%(default).0s' prints
        # nothing and keeps ArgumentDefaultsHelpFormatter from adding '(default: None)'
        help_text = f'{docs.get(f.name, "")} (default: {f.default})%(default).0s'
        if f.type in (bool, 'bool'):
            group.add_argument(*names, dest=f.name, default=None,
                               action=argparse.BooleanOptionalAction, help=help_text)
        else:
            kind = {'int': int, 'float': float, 'str': str}.get(str(f.type), f.type)
            group.add_argument(*names, dest=f.name, type=kind, default=None,
                               metavar=f.name.upper(), help=help_text)
        added.append(f.name)
    return added


def load_config_file(path: str) -> dict[str, Any]:
    """Field values from a YAML (.yaml, .yml) or TOML (.toml) file: a flat mapping, or one
    with sections (td3:, run:) whose entries are merged. Keys use field names (learning_rate)
    or flag names (learning-rate)."""
    p = pathlib.Path(path)
    if not p.is_file():
        raise ValueError(f'config file {path}: no such file')
    text = p.read_text()
    try:
        if p.suffix == '.toml':
            data = tomllib.loads(text)
        elif p.suffix in ('.yaml', '.yml'):
            import yaml  # noqa: PLC0415 - only for config files
            data = yaml.safe_load(text) or {}
        else:
            raise ValueError(f'config file {path}: use .yaml, .yml or .toml')
    except (tomllib.TOMLDecodeError, ValueError) as e:
        raise ValueError(f'config file {path}: {e}') from None
    except Exception as e:  # noqa: BLE001 - yaml's own errors
        raise ValueError(f'config file {path}: {type(e).__name__}: {e}') from None
    if not isinstance(data, dict):
        raise ValueError(f'config file {path}: expected a mapping of settings')
    flat: dict[str, Any] = {}
    for k, v in data.items():
        if isinstance(v, dict):
            flat.update(v)
        else:
            flat[k] = v
    return {k.replace('-', '_'): v for k, v in flat.items()}

"""The example scripts' command lines: a settings dataclass as a hydra structured config.

:func:`register` stores the dataclass as a typed config (hydra refuses a value of another
type, naming the setting) and a help page listing every setting with its default, its
choices and its meaning, taken from the comments on the dataclass's fields. :func:`settings`
turns the composed config back into the dataclass inside the script's ``@hydra.main``.
"""

from __future__ import annotations

import ast
import dataclasses
import inspect
import io
import os
import textwrap
import tokenize

from hydra.core.config_store import ConfigStore
from hydra.core.hydra_config import HydraConfig
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.errors import OverrideParseException
from hydra.experimental.callback import Callback
from hydra.types import RunMode
from omegaconf import DictConfig, OmegaConf, ValidationError, open_dict

__all__ = ["CheckSettings", "check_settings", "field_docs", "help_page", "register", "settings"]


def field_docs(cls, source: str | None = None) -> dict[str, str]:
    """``{name: meaning}`` for each field of the dataclass ``cls``: the comment lines right above
    the field and the comment ending its line, joined.

    Args:
        cls: a dataclass.
        source: its source code, where :func:`inspect.getsource` cannot find it.

    Examples:
        >>> from dataclasses import dataclass
        >>> source = '''
        ... @dataclass
        ... class Settings:
        ...     # gradient steps; a resumed run
        ...     # goes on to them
        ...     steps: int = 10
        ...     lr: float = 3e-4  # Adam's step size
        ... '''
        >>> exec(source)
        >>> field_docs(Settings, source)
        {'steps': 'gradient steps; a resumed run goes on to them',
         'lr': "Adam's step size"}
    """
    source = textwrap.dedent(source or inspect.getsource(cls))
    comments = {}  # line -> (comment, whether it stands alone on its line)
    for token in tokenize.generate_tokens(io.StringIO(source).readline):
        if token.type == tokenize.COMMENT:
            alone = not token.line[: token.start[1]].strip()
            comments[token.start[0]] = (token.string.lstrip("#").strip(), alone)
    (body,) = ast.parse(source).body
    docs = {}
    for node in body.body:
        if not isinstance(node, ast.AnnAssign):
            continue
        above, line = [], node.lineno - 1
        while comments.get(line, ("", False))[1]:
            above.insert(0, comments[line][0])
            line -= 1
        own = range(node.lineno, node.end_lineno + 1)  # a value wrapped over lines has its comment inside
        trailing = [comments[n][0] for n in own if n in comments and not comments[n][1]]
        docs[node.target.id] = " ".join([*above, *trailing])
    return docs


def help_page(
    cls, description: str, *, choices: dict | None = None, source: str | None = None, width: int = 100
) -> str:
    """The settings part of a script's ``--help``: each field of ``cls`` as ``name=default``, its
    type and choices, then its meaning (:func:`field_docs`).

    Examples:
        >>> from dataclasses import dataclass
        >>> source = '''
        ... @dataclass
        ... class Settings:
        ...     loss: str = "iql"  # the offline-RL loss
        ... '''
        >>> exec(source)
        >>> choices = {"loss": ("iql", "cql")}
        >>> print(help_page(Settings, "Trains.", choices=choices, source=source))
        Trains.
        <BLANKLINE>
        == Settings (override as key=value) ==
          loss=iql  (str: iql | cql)
              the offline-RL loss
    """
    docs = field_docs(cls, source)
    lines = [description.strip(), "", "== Settings (override as key=value) =="]
    for f in dataclasses.fields(cls):
        kind = f.type if isinstance(f.type, str) else f.type.__name__
        if choices and f.name in choices:
            kind += ": " + " | ".join(repr(c) if c == "" else str(c) for c in choices[f.name])
        lines.append(f"  {f.name}={f.default}  ({kind})")
        lines += textwrap.wrap(docs[f.name], width, initial_indent=" " * 6, subsequent_indent=" " * 6)
    return "\n".join(lines)


def register(cls, name: str, description: str, *, choices: dict | None = None, config_groups: bool = True) -> None:
    """Stores ``cls`` in hydra's config store as the schema ``name`` (a script's primary config
    lists it in its defaults) and its help page as the option ``name`` of ``hydra/help``.

    The help page is :func:`help_page`, then, with ``config_groups``, the groups of the script's
    config (its presets, sweeps: a script whose config has none passes False).
    """
    store = ConfigStore.instance()
    store.store(name=name, node=cls)
    groups = "\n\n== Config groups (group=option) ==\n$APP_CONFIG_GROUPS" if config_groups else ""
    template = (
        help_page(cls, description, choices=choices).replace("$", "$$")
        + groups
        + "\n\n-m runs a multirun (comma-separated values sweep); --cfg job prints the composed settings; "
        + "--hydra-help lists hydra's own flags."
    )
    store.store(
        group="hydra/help", name=name, node={"app_name": name, "header": "", "footer": "", "template": template}
    )


def settings(cls, config: DictConfig):
    """The dataclass ``cls`` of the composed ``config`` (its ``__post_init__`` checks it).

    In a multirun, the job's ``output_dir`` is the folder hydra gives the job: the sweep's
    ``output_dir`` joined with the job's overrides (``hydra.sweep.subdir``).
    """
    values = OmegaConf.to_container(config, resolve=True)
    if HydraConfig.initialized() and HydraConfig.get().mode == RunMode.MULTIRUN:
        sweep = HydraConfig.get().sweep
        values["output_dir"] = os.path.join(sweep.dir, sweep.subdir)
    return cls(**values)


class CheckSettings(Callback):
    """A hydra callback refusing settings that their dataclass refuses (its ``__post_init__``)
    before hydra makes the run's folder: a wrong value leaves no trace in a finished run's folder.

    A script's primary config names it under ``hydra.callbacks``; in a multirun it checks the
    settings common to the jobs, and each job checks its own as it starts.
    """

    def on_run_start(self, config: DictConfig, **kwargs) -> None:
        self._check(config)

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        self._check(config)
        # each swept value of a setting, in the settings common to the jobs
        params = config.hydra.sweeper.get("params") or {}
        lines = [*config.hydra.overrides.task, *(f"{key}={value}" for key, value in params.items())]
        parser = OverridesParser.create()
        for line in lines:
            try:
                (override,) = parser.parse_overrides([line])
            except OverrideParseException:  # hydra keeps an escaped value as it was given
                continue
            if override.is_sweep_override() and override.key_or_group in config:
                for value in override.sweep_string_iterator():
                    self._check(config, {override.key_or_group: value})

    @staticmethod
    def _check(config: DictConfig, changes: dict | None = None) -> None:
        HydraConfig.instance().set_config(config)  # for the settings that interpolate hydra's
        job = config.copy()
        with open_dict(job):
            del job["hydra"]
        try:
            for key, value in (changes or {}).items():
                OmegaConf.update(job, key, value)
            OmegaConf.to_object(job)
        except (ValueError, ValidationError) as error:
            # hydra turns a callback's exceptions into warnings and goes on: only an exit stops it
            raise SystemExit(f"refused, before any work: {error}") from None


def check_settings(cfg, *, choices: dict | None = None, positive=(), non_negative=(), unit_interval=()) -> None:
    """Raises ``ValueError`` naming the first setting of the dataclass ``cfg`` whose value has
    another type than its default, is not one of its ``choices``, or is out of its range:
    ``positive`` (> 0), ``non_negative`` (>= 0) or ``unit_interval`` ([0, 1]). The setting is
    named as its field, the key of the scripts' ``key=value`` overrides.

    Examples:
        >>> from dataclasses import dataclass
        >>> @dataclass
        ... class Settings:
        ...     steps: int = 10
        ...     loss: str = "iql"
        >>> check_settings(Settings(steps=0), positive=["steps"])
        Traceback (most recent call last):
        ...
        ValueError: steps must be positive, got 0.
        >>> check_settings(Settings(loss="ppo"), choices={"loss": ("iql", "cql")})
        Traceback (most recent call last):
        ...
        ValueError: loss must be one of ['iql', 'cql'], got 'ppo'.
    """
    for f in dataclasses.fields(cfg):
        value, name = getattr(cfg, f.name), f.name
        kind = type(f.default)
        accepted = (int, float) if kind is float else kind  # an int is a float setting's value too
        if not isinstance(value, accepted) or (kind is not bool and isinstance(value, bool)):
            raise ValueError(f"{name} must be a {kind.__name__}, got {value!r}.")
        if choices and f.name in choices and value not in choices[f.name]:
            raise ValueError(f"{name} must be one of {list(choices[f.name])}, got {value!r}.")
        if f.name in positive and not value > 0:
            raise ValueError(f"{name} must be positive, got {value!r}.")
        if f.name in non_negative and not value >= 0:
            raise ValueError(f"{name} must be non-negative, got {value!r}.")
        if f.name in unit_interval and not 0.0 <= value <= 1.0:
            raise ValueError(f"{name} must be in [0, 1], got {value!r}.")

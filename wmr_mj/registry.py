"""The named parts a scenario can ask for, one registry per kind: controllers, trajectories,
disturbances and IN estimators (docs/api.md, "Registering your own").

A registry maps a name to a factory: a callable, or a "module:attr" string imported the first
time the name is used. Each entry has tags (the tag "paper" puts a name into `wmr-mj paper`'s
default matrix), display metadata (a colour), and options: the keyword parameters of its
factory, whose defaults are the table a scenario starts from when it names the entry (unless
`defaults` are given). Parameters the project passes itself (the robot's parameters, the
control step) are not options.

The built-in names are declared at the bottom as strings, so that filling the registries
imports nothing but this module. Names of installed packages come from the entry-point groups
`wmr_mj.controllers`, `wmr_mj.trajectories`, `wmr_mj.disturbances` and `wmr_mj.inertia`, looked
up the first time a registry lists or resolves a name; an entry point's object is the factory,
optionally carrying `tags` and `defaults` attributes (and `check`, see `Entry.check`). A
built-in or in-process name wins over an entry point of the same name.
"""

from __future__ import annotations

import copy
import importlib
import sys
from collections.abc import Callable, Iterator, Mapping
from typing import Any

from wmr_mj.errors import InputError

# The keys every trajectory table has besides its factory's options: the time of one traversal
# or the speed along the path (wmr_mj/trajectories/registry.py).
TIMING_KEYS: tuple[str, ...] = ("period", "speed")

BUILT_IN, IN_PROCESS = "built-in", "in-process"


def _plain(value: Any) -> Any:
    """A default as TOML/JSON data: tuples lists, mappings dicts, numpy scalars Python numbers."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (tuple, list)):
        return [_plain(v) for v in value]
    item = getattr(value, "item", None)  # a numpy scalar, without importing numpy
    if item is not None and type(value).__module__ == "numpy":
        return item()
    return copy.deepcopy(value)


def _import(target: str) -> Any:
    module, _, attr = target.partition(":")
    obj: Any = importlib.import_module(module)
    for part in attr.split(".") if attr else ():
        obj = getattr(obj, part)
    return obj


class Entry:
    """One registered name. Its factory is imported on first use (`factory`)."""

    def __init__(self, registry: Registry, name: str, target: Any, origin: str,
                 tags: frozenset[str], defaults: Mapping[str, Any] | None,
                 check: Callable[..., None] | str | None, meta: dict[str, Any]) -> None:
        self.registry, self.name, self.origin = registry, name, origin
        self._target = target
        self._tags = tags
        self._defaults = None if defaults is None else _plain(defaults)
        self._check = check
        self.meta = meta
        self._factory: Callable[..., Any] | None = target if callable(target) else None
        self._signature: tuple[tuple[str, ...], tuple[str, ...], bool, frozenset[str]] | None \
            = None

    @property
    def loaded(self) -> bool:
        return self._factory is not None

    @property
    def plugin(self) -> bool:
        """Whether it comes from an entry point (whose tags are known once it is imported)."""
        return self.origin not in (BUILT_IN, IN_PROCESS)

    @property
    def factory(self) -> Callable[..., Any]:
        """The factory, imported now if it was declared by name or as an entry point. A factory
        that does not import is bad input on the registry's field, in one line."""
        if self._factory is None:
            target = self._target
            try:
                obj = _import(target) if isinstance(target, str) else target.load()
            except Exception as e:  # whatever a broken plugin raises on import
                raise InputError(self.registry.field, self.name,
                                 f"a {self.registry.kind} whose factory imports ({self.origin}: "
                                 f"{type(e).__name__}: {e})") from None
            if not callable(obj):
                raise InputError(self.registry.field, self.name,
                                 f"a {self.registry.kind} whose factory is callable "
                                 f"({self.origin} is a {type(obj).__name__})")
            self._factory = obj
        return self._factory

    @property
    def tags(self) -> frozenset[str]:
        """Its tags: those given at registration, and a loaded factory's `tags` attribute."""
        extra = getattr(self._factory, "tags", ()) if self._factory is not None else ()
        return self._tags | frozenset(extra)

    def _parameters(self) -> tuple[tuple[str, ...], tuple[str, ...], bool, frozenset[str]]:
        """(options, required options, takes **options, every keyword it accepts)."""
        if self._signature is None:
            import inspect

            try:
                params = list(inspect.signature(self.factory).parameters.values())
            except (TypeError, ValueError):  # a builtin without a signature: take anything
                self._signature = ((), (), True, frozenset())
                return self._signature
            named = (inspect.Parameter.POSITIONAL_OR_KEYWORD, inspect.Parameter.KEYWORD_ONLY)
            rest = params[self.registry.positional:]
            keywords = [p for p in rest if p.kind in named]
            options = [p for p in keywords if p.name not in self.registry.reserved]
            self._signature = (
                tuple(p.name for p in options),
                tuple(p.name for p in options if p.default is inspect.Parameter.empty),
                any(p.kind is inspect.Parameter.VAR_KEYWORD for p in params),
                frozenset(p.name for p in keywords))
        return self._signature

    @property
    def options(self) -> tuple[str, ...]:
        """The keys a scenario table may set for this entry (its factory's keyword options, or
        the given defaults' keys)."""
        names = self._parameters()[0]
        if self._defaults is not None:
            names = tuple(dict.fromkeys([*self._defaults, *names]))
        return names

    @property
    def required(self) -> tuple[str, ...]:
        """Options without a default: a table must set them."""
        given = self._defaults or {}
        return tuple(k for k in self._parameters()[1] if k not in given)

    @property
    def open(self) -> bool:
        """Whether the factory takes any option (it has **options): its table is not checked."""
        return self._parameters()[2]

    def accepts(self, keyword: str) -> bool:
        """Whether the factory takes `keyword` (one the project passes, such as `dt`)."""
        sig = self._parameters()
        return sig[2] or keyword in sig[3]

    def defaults(self) -> dict[str, Any]:
        """The table a scenario naming this entry starts from (without the `name` key): the
        defaults given at registration, else the factory's `defaults` attribute, else the
        defaults of its keyword options. A fresh copy, as plain data."""
        if self._defaults is not None:
            return copy.deepcopy(self._defaults)
        given = getattr(self.factory, "defaults", None)
        if isinstance(given, Mapping):
            return _plain(given)
        import inspect

        try:
            params = inspect.signature(self.factory).parameters
        except (TypeError, ValueError):
            return {}
        return {k: _plain(params[k].default) for k in self._parameters()[0]
                if params[k].default is not inspect.Parameter.empty}

    @property
    def check(self) -> Callable[..., None] | None:
        """An optional `check(scenario)` that refuses (InputError) what the factory cannot use,
        when the scenario is resolved, before any run: given at registration, or the factory's
        `check` attribute."""
        c = self._check
        if isinstance(c, str):
            c = self._check = _import(c)
        return c if c is not None else getattr(self.factory, "check", None)


class Registry:
    """The names of one kind. `field` names the scenario key that picks one (in messages);
    `reserved` are the keywords the project passes to every factory itself; `positional` the
    number of leading positional parameters it passes (a trajectory's timing, a disturbance's
    times)."""

    def __init__(self, kind: str, group: str, field: str, reserved: tuple[str, ...] = (),
                 positional: int = 0) -> None:
        self.kind, self.group, self.field = kind, group, field
        self.reserved, self.positional = frozenset(reserved), positional
        self._entries: dict[str, Entry] = {}
        self._discovered = False

    def register(self, name: str, factory: Callable[..., Any] | str, *,
                 tags: tuple[str, ...] | list[str] | frozenset[str] = (),
                 defaults: Mapping[str, Any] | None = None,
                 check: Callable[..., None] | str | None = None,
                 origin: str = IN_PROCESS, **meta: Any) -> None:
        """Make `factory` available as `name`, replacing an earlier entry of that name.

        `factory` is a callable or a "module:attr" string (imported on first use). `tags`
        (strings) and `meta` (display data, such as `color=(r, g, b)`) are kept with it;
        `defaults` replaces the defaults read from the factory's signature.
        """
        if not isinstance(name, str) or not name.strip() or name != name.strip():
            raise InputError(self.field, name, "a non-empty name without surrounding spaces")
        if "," in name or "=" in name:
            # they would split a `paper --controllers` list or a sweep value
            raise InputError(self.field, name, "a name without ',' or '='")
        if not (callable(factory) or (isinstance(factory, str) and ":" in factory)):
            raise TypeError(f"{self.kind} {name!r}: the factory must be callable or a "
                            f"'module:attr' string, not {type(factory).__name__}")
        if isinstance(tags, str):
            tags = (tags,)
        self._entries[name] = Entry(self, name, factory, origin, frozenset(tags), defaults,
                                    check, dict(meta))

    def unregister(self, name: str) -> None:
        """Forget `name` (no error if it is not registered)."""
        self._entries.pop(name, None)

    def _discover(self) -> None:
        """Add the names of the entry-point group, once (their modules are not imported)."""
        if self._discovered:
            return
        self._discovered = True
        for ep in _entry_points(self.group):
            known = self._entries.get(ep.name)
            origin = f"entry point {ep.name} = {ep.value!r} ({self.group})"
            if known is None:
                self._entries[ep.name] = Entry(self, ep.name, ep, origin, frozenset(), None,
                                               None, {})
            elif known.origin != origin:
                print(f"wmr-mj: warning: {origin} is ignored: {self.kind} {ep.name!r} is "
                      f"already the {known.origin} one", file=sys.stderr)

    def names(self, tag: str | None = None) -> tuple[str, ...]:
        """Every name, built-ins first; with `tag`, those that carry it (an entry point's
        factory is imported to read its tags)."""
        self._discover()
        if tag is None:
            return tuple(self._entries)
        return tuple(n for n, e in self._entries.items() if tag in e.tags
                     or (e.plugin and not e.loaded and tag in _loaded_tags(e)))

    def __contains__(self, name: object) -> bool:
        self._discover()
        return name in self._entries

    def __iter__(self) -> Iterator[str]:
        return iter(self.names())

    def __len__(self) -> int:
        return len(self.names())

    def get(self, name: Any, field: str | None = None) -> Entry:
        """The entry of `name`; an unknown name is bad input on `field` (the registry's)."""
        self._discover()
        entry = self._entries.get(name) if isinstance(name, str) else None
        if entry is None:
            import difflib

            near = difflib.get_close_matches(str(name), list(self._entries), n=1)
            hint = f" (did you mean {near[0]!r}?)" if near else ""
            raise InputError(field or self.field, name, f"one of {list(self._entries)}{hint}")
        return entry

    def meta(self, name: str) -> dict[str, Any]:
        """The display metadata of `name` ({} if unknown), without importing its factory."""
        entry = self._entries.get(name)
        return entry.meta if entry is not None else {}

    def in_process(self) -> list[tuple[str, dict[str, Any]]]:
        """The names registered in this process (not built-in, not entry points), with what
        `register` needs to repeat them elsewhere (pool workers)."""
        return [(n, {"factory": e._target, "tags": tuple(e._tags), "defaults": e._defaults,
                     "check": e._check, **e.meta})
                for n, e in self._entries.items() if e.origin == IN_PROCESS]


_ENTRY_POINTS: list[Any] = []


def _entry_points(group: str) -> list[Any]:
    """The entry points of `group` among the installed distributions, read once for every
    group (each read scans every distribution's metadata)."""
    if not _ENTRY_POINTS:
        from importlib.metadata import entry_points

        _ENTRY_POINTS.append(entry_points())
    return list(_ENTRY_POINTS[0].select(group=group))


def _loaded_tags(entry: Entry) -> frozenset[str]:
    try:
        entry.factory  # noqa: B018  (imports it; its `tags` attribute counts)
    except InputError as e:
        print(f"wmr-mj: warning: {e}", file=sys.stderr)
        return frozenset()
    return entry.tags


# Controllers: factory(*, params: RobotParams, dt: float, **options) -> a controller with
# reset() and step(obs, ref) -> (tau_r, tau_l) (docs/api.md).
CONTROLLERS = Registry("controller", "wmr_mj.controllers", "controller.name",
                       reserved=("params", "dt"))
# Trajectories: factory(timing: Timing, **options) -> a Reference (trajectories/registry.py).
# A factory that takes the keyword `environment` also receives the scenario's [environment] table
# (the planned path plans through its map).
TRAJECTORIES = Registry("trajectory", "wmr_mj.trajectories", "trajectory.name",
                        reserved=("environment",), positional=1)
# Disturbances: factory(t: ndarray, *, params: RobotParams, dt: float, **options) -> the
# (len(t), 2) torques [right, left] in N m (wmr_mj/disturbances.py).
DISTURBANCES = Registry("disturbance", "wmr_mj.disturbances", "disturbance.name",
                        reserved=("params", "dt"), positional=1)
# IN estimators: factory(*, params: RobotParams, **options) -> an object whose
# estimate(phi) -> (INR, INL) in kg m^2 (controllers/inertia.py).
INERTIAS = Registry("IN estimator", "wmr_mj.inertia", "controller.inertia.kind",
                    reserved=("params", "field"))

KINDS: dict[str, Registry] = {"controller": CONTROLLERS, "trajectory": TRAJECTORIES,
                              "disturbance": DISTURBANCES, "inertia": INERTIAS}


def register_controller(name: str, factory: Callable[..., Any] | str, *,
                        tags: tuple[str, ...] = (), defaults: Mapping[str, Any] | None = None,
                        **meta: Any) -> None:
    """Make a controller available by name in scenarios, `wmr-mj run --controller`, `paper
    --controllers`, `sweep --param controller.name=...` and `wmr_mj.simulate`.

    `factory(*, params, dt, **options)` receives the robot's parameters
    (wmr_mj.params.RobotParams), the control step in seconds and the scenario's `[controller]`
    keys other than `name`, and returns an object with `reset()` and `step(obs, ref) ->
    (tau_r, tau_l)` (docs/api.md). Its keyword options with defaults are the `[controller]`
    table's defaults for this name, unless `defaults` is given; a factory with **options takes
    any key. `tags=("paper",)` adds it to `wmr-mj paper`'s default matrix.
    """
    CONTROLLERS.register(name, factory, tags=tags, defaults=defaults, **meta)


def register_disturbance(name: str, factory: Callable[..., Any] | str, *,
                         tags: tuple[str, ...] = (), defaults: Mapping[str, Any] | None = None,
                         **meta: Any) -> None:
    """Make a disturbance available as `disturbance.name`.

    `factory(t, *, params, dt, **options)` returns the torques acting on the wheels at the
    control steps `t` (s), an array of shape (len(t), 2), [right, left], N m; options are the
    `[disturbance]` keys other than `name`.
    """
    DISTURBANCES.register(name, factory, tags=tags, defaults=defaults, **meta)


def register_inertia(name: str, factory: Callable[..., Any] | str, *,
                     tags: tuple[str, ...] = (), defaults: Mapping[str, Any] | None = None,
                     **meta: Any) -> None:
    """Make an IN estimator available as `controller.inertia.kind` (the built-in cascade's).

    `factory(*, params, **options)` returns an object whose `estimate(phi) -> (INR, INL)` gives
    the estimated inertia per wheel, kg m^2, at heading phi (rad, unwrapped); options are the
    `[controller.inertia]` keys other than `kind`.
    """
    INERTIAS.register(name, factory, tags=tags, defaults=defaults, **meta)


def register_trajectory(name: str, factory: Callable[..., Any] | str, *, timing: Any = None,
                        tags: tuple[str, ...] = (), **meta: Any) -> None:
    """Make a reference path available as `trajectory.name` (`wmr-mj run --trajectory`).

    `factory(timing, **options)` returns a Reference (wmr_mj.trajectories.base): `tabulate(t)`
    -> (len(t), 8) columns x, y, vx, vy, ax, ay, psi, psi_dot of P, and `period`, `length`. Its
    first parameter receives a Timing (a period or a speed); `timing` is the path's default
    (else the factory's `default_timing` attribute, else one traversal in 360 s). The options
    `period` and `speed` belong to every trajectory and cannot be the factory's.
    """
    if isinstance(name, str) and name.lower().endswith(".csv"):
        raise InputError("trajectory.name", name, "a non-empty name not ending in .csv")
    if callable(factory):
        check_trajectory_factory(name, factory)
    if timing is not None:
        if not callable(getattr(timing, "period_for", None)):
            raise TypeError(f"trajectory factory {name!r}: the default timing must be a Timing")
        meta["timing"] = timing
    TRAJECTORIES.register(name, factory, tags=tags, **meta)


def check_trajectory_factory(name: str, factory: Callable[..., Any]) -> None:
    """A trajectory factory takes the timing first and none of TIMING_KEYS as an option."""
    import inspect

    params = list(inspect.signature(factory).parameters.values())
    if not params or params[0].kind not in (inspect.Parameter.POSITIONAL_ONLY,
                                            inspect.Parameter.POSITIONAL_OR_KEYWORD):
        raise TypeError(f"trajectory factory {name!r} must take the timing as first parameter")
    clash = [p.name for p in params[1:] if p.name in TIMING_KEYS]
    if clash:
        raise TypeError(f"trajectory factory {name!r}: option {clash[0]!r} is a key of every "
                        "trajectory (the timing)")


def in_process_registrations() -> list[tuple[str, str, bytes | str]]:
    """Every in-process registration, as (kind, name, pickled register() arguments): what a
    worker process repeats (`replay`) so that the names resolve there too. A factory that no
    other process can have (one that cannot be pickled: a lambda, a closure; or one defined in
    an interactive session) comes as (kind, name, why) instead, and `replay` makes its runs
    say so."""
    import pickle

    main = sys.modules.get("__main__")
    out: list[tuple[str, str, bytes | str]] = []
    for kind, reg in KINDS.items():
        for name, kw in reg.in_process():
            if (getattr(kw["factory"], "__module__", None) == "__main__"
                    and not getattr(main, "__file__", None)):
                # Pickled by reference to a module no other process can import.
                out.append((kind, name, "it is defined in an interactive session; put it in a "
                                        "module, or run with jobs = 1"))
                continue
            try:
                out.append((kind, name, pickle.dumps(kw)))
            except Exception as e:  # any pickling failure: not portable
                out.append((kind, name, f"it does not pickle, {type(e).__name__}: {e}; "
                                        "register a module-level function or class, or run "
                                        "with jobs = 1"))
    return out


def unportable(registrations: list[tuple[str, str, bytes | str]]
               ) -> list[tuple[str, str, bytes | str]]:
    """The entries of `in_process_registrations` that no other process can have: what a
    forked worker, which inherits the rest, still replays, so that their runs fail there as
    they would in a spawned one."""
    return [r for r in registrations if isinstance(r[2], str)]


def replay(registrations: list[tuple[str, str, bytes | str]]) -> dict[tuple[str, str], str]:
    """Register again what `in_process_registrations` gave, in another process. One that does
    not unpickle here (a factory defined in an interactive session's __main__, or in a module
    this process cannot import), or did not pickle at all, is skipped: its name stays unknown
    in this process. Returns those, {(kind, name): why}, for `unloaded_names`."""
    import pickle

    failed = {}
    for kind, name, data in registrations:
        if isinstance(data, str):
            failed[(kind, name)] = data
            continue
        try:
            kw = pickle.loads(data)
        except Exception as e:  # whatever unpickling a foreign object raises
            failed[(kind, name)] = f"{type(e).__name__}: {e}; install its module where the " \
                                   "runs run"
            continue
        KINDS[kind].register(name, **kw)
    return failed


def unloaded_names(sc: Mapping[str, Any], failed: Mapping[tuple[str, str], str]) -> str | None:
    """One line naming the names of scenario `sc` that `replay` could not register here (None if
    it uses none of them): its run would otherwise fail as if the name were unknown."""
    bad = []
    for (kind, name), why in failed.items():
        value: Any = sc
        for key in KINDS[kind].field.split("."):
            value = value.get(key) if isinstance(value, Mapping) else None
        if value == name:
            bad.append(f"{KINDS[kind].field} {name!r} ({why})")
    if not bad:
        return None
    return (f"registered in the command's process, but its factory does not load in this "
            f"worker: {'; '.join(bad)}")


# --- The built-in names ------------------------------------------------------------------------
# Colours per controller: matplotlib's tab10, so that the figures and the replay agree.
for _name, _target, _color in (("pd", "wmr_mj.controllers.tracking:PD", (214, 39, 40)),
                               ("afc", "wmr_mj.controllers.tracking:AFC", (31, 119, 180)),
                               ("pd-afc", "wmr_mj.controllers.tracking:PD_AFC", (44, 160, 44))):
    CONTROLLERS.register(_name, _target, tags=("paper",), origin=BUILT_IN, color=_color)
for _name, _target in (("circle", "wmr_mj.trajectories.circle:Circle"),
                       ("leaf", "wmr_mj.trajectories.leaf:Leaf"),
                       ("roundabout", "wmr_mj.environment.registry:roundabout_reference")):
    TRAJECTORIES.register(_name, _target, tags=("paper",), origin=BUILT_IN)
TRAJECTORIES.register("planned", "wmr_mj.environment.registry:planned_reference",
                      origin=BUILT_IN)
for _name in ("none", "paper", "feasible"):
    DISTURBANCES.register(_name, f"wmr_mj.disturbances:{_name}", tags=("paper",),
                          origin=BUILT_IN)
for _name in ("fuzzy", "constant", "model"):
    INERTIAS.register(_name, f"wmr_mj.controllers.inertia:{_name}_inertia", origin=BUILT_IN)
del _name, _target, _color

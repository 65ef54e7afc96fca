"""What ``--objects`` names: object set names, folders of meshes and object ids, in any mix."""

from __future__ import annotations

from pathlib import Path


def default_objects() -> str:
    from cotograsp_gym.objects import available_object_sets

    return "default" if "default" in available_object_sets() else "primitives"


def is_object_folder(spec: str) -> bool:
    from cotograsp_gym.objects import available_object_sets

    return spec not in available_object_sets() and Path(spec).expanduser().is_dir()


def object_items(spec: str) -> list[str]:
    """The items of ``--objects``: a set name or a folder as a whole (a folder path may hold
    a comma), else its comma-separated items."""
    if _is_object_set_or_folder(spec):
        return [spec]
    return [item.strip() for item in spec.split(",") if item.strip()]


def _is_object_set_or_folder(spec: str) -> bool:
    from cotograsp_gym.objects import available_object_sets

    return spec in available_object_sets() or is_object_folder(spec)


def object_ids(spec: str, workers: int = 1) -> tuple[list[str], list[dict[str, str]]]:
    """(usable object ids, skipped objects with their reasons) of ``--objects``: a comma list
    of set names, folders of meshes and object ids, in any mix.

    A set name or a folder of meshes opens the whole set (bad meshes are skipped with a
    reason, never stopping the run; objects not yet in the cache are built in ``workers``
    processes); any other item is an object id.

    Raises:
        AssetNotFoundError: an item that is neither an id of a known set nor an existing
            folder ("meshes/nope"): says the folder does not exist, not every id.
        UnknownObjectError: a mistyped id of a known set (with a close match).
    """
    from cotograsp_gym.objects import get_object, load_object_set, open_object_set

    ids: list[str] = []
    skipped: list[dict[str, str]] = []
    for item in object_items(spec):
        if _is_object_set_or_folder(item):
            opened = open_object_set(item, workers=workers)
            load_object_set(item)  # registers a folder's ids in this process
            skipped += [{"id": s.id, "file": s.file, "reason": s.reason} for s in opened.skipped]
            ids += [o.id for o in opened.objects]
        else:
            _refuse_missing_folder(item)
            ids.append(get_object(item).id)
    return ids, skipped


def _refuse_missing_folder(item: str) -> None:
    """An item whose set part names no object set and is close to none ("meshes/nope") is
    a folder path that does not exist: say so, rather than list every object id."""
    import difflib

    from cotograsp_gym.errors import AssetNotFoundError
    from cotograsp_gym.objects import available_object_sets

    set_name = item.rpartition("/")[0]
    sets = list(available_object_sets())
    if not set_name or set_name in sets or set_name.startswith("folder:") or difflib.get_close_matches(set_name, sets, n=1):
        return  # a bare name, an id of a known set, or a typo of one (the id error suggests it)
    raise AssetNotFoundError(
        f"--objects: {item!r} is neither an object id (there is no object set {set_name!r}; sets: "
        f"{', '.join(sets)}) nor a folder ({Path(item).expanduser().resolve()} does not exist)"
    )


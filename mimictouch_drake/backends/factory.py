"""MakeBackend: the backend a command's --backend and --ray_address name."""

from __future__ import annotations

from mimictouch_drake.backends.backend import Backend

BACKENDS = ("local", "ray")


def MakeBackend(kind: str = "local", *, address: str | None = None) -> Backend:
    """The backend named `kind` ("local": worker processes here; "ray": Ray actors on the local
    Ray instance this starts, or, with `address`, on that cluster: "auto" joins the running one).
    Without Ray installed, "ray" is an error that says how to install it."""
    if kind not in BACKENDS:
        raise ValueError(f"backend: expected one of {list(BACKENDS)}, got {kind!r}")
    if kind == "local":
        if address is not None:
            raise ValueError("ray_address: only with the ray backend (--backend ray)")
        from mimictouch_drake.backends.local import LocalBackend

        return LocalBackend()
    from mimictouch_drake.backends.ray_cluster import RayBackend

    return RayBackend(address)

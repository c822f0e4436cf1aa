"""The recorded scene drawn with matplotlib (issue 20's fallback where no browser viewer runs): a
3D frame of the hull in the flow, and an animation of the run, from the bag's scene/markers
messages themselves (read with rosbags, so no ROS is needed). scripts/report writes scene.png
and scene.gif beside the letter's figures when the bag holds a scene."""

from __future__ import annotations

import struct
from io import BytesIO
from pathlib import Path

import numpy as np

from ll_common.interfaces import SCENE
from ll_description.core.frames import quaternion_matrix
from ll_viz.core.scene import FLOW, FLOW_RGBA, HULL, HULL_RGBA, MODULES, PATH, WRENCH

# visualization_msgs/Marker types and actions used by the scene
CYLINDER, SPHERE_LIST, ARROW, LINE_STRIP, LINE_LIST, DELETE = 3, 7, 0, 4, 5, 2


def scene_messages(bag: Path, namespace: str = "") -> list[tuple[int, bytes]]:
    """(stamp ns, CDR bytes) of every recorded scene of at least one marker, in stamp order
    (decode_scene decodes one: a 60-s bag holds 600 scenes, a drawing 1 to 61)."""
    from ll_recording.bag import iter_raw

    name = SCENE.resolved(namespace)
    out = []
    for topic, _, _, data in iter_raw(bag):
        if topic == name:
            data = bytes(data)
            st = _first_stamp(data)
            if st is None:  # not little-endian CDR: read whole
                arr = decode_scene(data)
                if not arr.markers:
                    continue
                stamp = arr.markers[0].header.stamp
                st = stamp.sec * 1_000_000_000 + stamp.nanosec
            elif st < 0:  # an empty MarkerArray
                continue
            out.append((st, data))
    out.sort(key=lambda x: x[0])
    return out


def decode_scene(data: bytes):
    """A recorded scene, decoded by rosbags (no ROS needed)."""
    from ll_recording.bag import typestore

    return typestore().deserialize_cdr(data, "visualization_msgs/msg/MarkerArray")


def _first_stamp(data: bytes) -> int | None:
    """The first marker's header stamp [ns] of a little-endian CDR MarkerArray (the markers' count,
    then the first marker, which begins with its header), -1 for no marker; None for another
    encapsulation."""
    from ll_recording.bag import leading_stamp_ns

    if len(data) < 8 or data[:4] != b"\x00\x01\x00\x00":
        return None
    if struct.unpack_from("<I", data, 4)[0] == 0:
        return -1
    return leading_stamp_ns(data, at=8)


def _xyz(points) -> np.ndarray:
    return np.array([[p.x, p.y, p.z] for p in points]).reshape(-1, 3)


def draw(ax, arr, half_width: float = 1.5) -> None:
    """One scene on a 3D axes, centred on the hull."""
    ax.cla()
    by = {(m.ns, m.id): m for m in arr.markers if m.action != DELETE}
    hull = by.get((HULL, 0))
    centre = np.zeros(3)
    if hull is not None:
        p, o = hull.pose.position, hull.pose.orientation
        centre = np.array([p.x, p.y, p.z])
        R = quaternion_matrix((o.x, o.y, o.z, o.w))
        r, L = 0.5 * hull.scale.x, hull.scale.z
        th, z = np.meshgrid(np.linspace(0, 2 * np.pi, 24), np.linspace(-0.5 * L, 0.5 * L, 2))
        local = np.stack([r * np.cos(th), r * np.sin(th), z], -1) @ R.T + centre
        ax.plot_surface(local[..., 0], local[..., 1], local[..., 2], color=HULL_RGBA[:3], alpha=0.35, linewidth=0)
    mods = by.get((MODULES, 0))
    if mods is not None:
        pts = _xyz(mods.points)
        colors = [(c.r, c.g, c.b) for c in mods.colors]
        ax.scatter(pts[:, 0], pts[:, 1], pts[:, 2], c=colors, s=40, edgecolors="k", linewidths=0.4, depthshade=False)
    for mid, label in ((0, "lateral line"), (1, "true")):
        a = by.get((WRENCH, mid))
        if a is not None and len(a.points) == 2:
            s, e = _xyz(a.points)
            ax.quiver(*s, *(e - s), color=(a.color.r, a.color.g, a.color.b), linewidth=2, label=f"force ({label})")
    # on a white page: the reference dark and dashed (the markers' light grey is for a viewer's dark one)
    for mid, label, style in (
        (0, "travelled path", dict(color="tab:green", lw=1.5)),
        (1, "reference path", dict(color="0.2", lw=1, ls="--")),
    ):
        line = by.get((PATH, mid))
        if line is not None:
            pts = _xyz(line.points)
            ax.plot(pts[:, 0], pts[:, 1], pts[:, 2], label=label, **style)
    flow = by.get((FLOW, 0))
    if flow is not None and flow.points:
        seg = _xyz(flow.points).reshape(-1, 2, 3)
        d = seg[:, 1] - seg[:, 0]
        ax.quiver(seg[:, 0, 0], seg[:, 0, 1], seg[:, 0, 2], d[:, 0], d[:, 1], d[:, 2], color=FLOW_RGBA[:3], lw=0.6)
    ax.set_xlim(centre[0] - half_width, centre[0] + half_width)
    ax.set_ylim(centre[1] - half_width, centre[1] + half_width)
    ax.set_zlim(centre[2] - half_width / 3, centre[2] + half_width / 3)
    ax.set_xlabel("odom x [m]")
    ax.set_ylabel("odom y [m]")
    ax.set_zlabel("z [m]")
    ax.view_init(elev=55, azim=-70)


def render(bag: Path, out_dir: Path, namespace: str = "", gif: bool = True, gif_period: float = 1.0) -> list[Path]:
    """scene.png (the scene at the middle of the run) and, with gif, scene.gif (one scene per
    gif_period of sim time, 5 frames per second); [] when the bag holds no scene."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from PIL import Image

    scenes = scene_messages(bag, namespace)
    if not scenes:
        return []
    out_dir.mkdir(parents=True, exist_ok=True)
    fig = plt.figure(figsize=(7, 5.5))
    ax = fig.add_subplot(projection="3d")
    t, data = scenes[len(scenes) // 2]
    draw(ax, decode_scene(data))
    ax.legend(loc="upper left", fontsize=7)
    ax.set_title(f"CephaloBot at t = {t * 1e-9:.1f} s: modules by dynamic pressure (blue -, red +)", fontsize=9)
    png = out_dir / "scene.png"
    fig.savefig(png, dpi=110)
    if not gif:
        plt.close(fig)
        return [png]
    picked, next_t = [], None
    for t, data in scenes:
        if next_t is None or t >= next_t:
            picked.append((t, data))
            next_t = t + int(gif_period * 1e9)
    # Each frame drawn once, by the frame's own savefig, as matplotlib's PillowWriter grabs it (its
    # FuncAnimation.save drew each frame twice: once after the update, once in the grab); the same
    # GIF, byte for byte, in half the time.
    frames = []
    dpi = 70
    w, h = fig.get_size_inches()
    size = int(w * dpi + 1e-8), int(h * dpi + 1e-8)
    for t, data in picked:
        draw(ax, decode_scene(data))
        ax.set_title(f"t = {t * 1e-9:.1f} s", fontsize=9)
        buf = BytesIO()
        fig.savefig(buf, format="rgba", dpi=dpi)
        im = Image.frombuffer("RGBA", size, buf.getbuffer(), "raw", "RGBA", 0, 1)
        frames.append(im if im.getextrema()[3][0] < 255 else im.convert("RGB"))
    path = out_dir / "scene.gif"
    frames[0].save(path, save_all=True, append_images=frames[1:], duration=int(1000 / 5), loop=0)
    plt.close(fig)
    return [png, path]

"""The room factor of the table shift: the table room's light, table surface and walls, drawn per scene.

A real table is seen under whatever light the room has: warm lamps or cool daylight, bright or dim,
from the side, from behind the objects or from above; on wood, laminate or a tablecloth; in front of a
wall of any colour. :func:`draw_room_look` draws one such look from a scene's random stream and
:class:`RoomLooks` puts it on the compiled model (light and colour arrays only: no recompilation and no
texture upload, a scene switch stays below 2 ms) or puts the model's own table room back.
"""
from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

#: Light colour (RGB, brightest channel 1) against colour temperature in kelvin, rounded from the
#: blackbody locus (Mitchell Charity's table, CIE 1964 10-degree observer): 2700 K lamp to 8500 K shade.
_KELVIN = np.array([2700, 3500, 4500, 5500, 6500, 7500, 8500], float)
_KELVIN_RGB = np.array([(1.00, 0.65, 0.36), (1.00, 0.76, 0.54), (1.00, 0.85, 0.72), (1.00, 0.93, 0.87),
                        (1.00, 0.98, 1.00), (0.91, 0.92, 1.00), (0.85, 0.88, 1.00)])
#: Table surfaces: material names of sim/world.xml (the first is the room's own).
TABLE_MATERIALS = ("tt_wood", "tt_dark_wood", "tt_laminate", "tt_cloth", "tt_grey")
#: Wall paints (RGB).
WALL_PAINTS = ((0.92, 0.91, 0.87), (0.86, 0.78, 0.62), (0.72, 0.74, 0.76), (0.62, 0.72, 0.84),
               (0.64, 0.78, 0.62), (0.84, 0.64, 0.56), (0.40, 0.42, 0.46))


def kelvin_rgb(kelvin: float) -> np.ndarray:
    """RGB float [3] (brightest channel 1) of light at ``kelvin`` (2700-8500 K, clamped)."""
    k = float(np.clip(kelvin, _KELVIN[0], _KELVIN[-1]))
    return np.array([np.interp(k, _KELVIN, _KELVIN_RGB[:, c]) for c in range(3)])


@dataclass(frozen=True)
class RoomLook:
    """One look of the table room.

    Attributes:
        kelvin: colour temperature of the main light (K). main_level: its brightest channel (0-1 of
            full scale). main_dir: unit vector float [3] the main (directional) light shines along.
        fill_level: brightness of the ceiling spot (0-1). fill_pos: its position float [3] (metres).
        ambient: the headlight's ambient and diffuse level (0-1).
        table: material name of the table top (one of :data:`TABLE_MATERIALS`).
        wall: RGB of the back and side walls. floor_tint: RGB multiplying the floor's tiles.
    """

    kelvin: float
    main_level: float
    main_dir: tuple[float, float, float]
    fill_level: float
    fill_pos: tuple[float, float, float]
    ambient: float
    table: str
    wall: tuple[float, float, float]
    floor_tint: tuple[float, float, float]


def draw_room_look(rng: np.random.Generator) -> RoomLook:
    """A random look: 3500-6000 K (warm lamps to daylight, as a camera's white balance leaves them), the
    main light at 70-100 % from 30-75 degrees above the horizon, from the camera's side of the objects (at
    most 70 degrees from it: a side light leaves half of each object dark), a dimmer fill, one of the table
    surfaces, a wall paint and a floor tint."""
    az = rng.uniform(-np.radians(70.0), np.radians(70.0))  # 0: shining along +x, away from the robot
    el = np.radians(rng.uniform(30.0, 75.0))
    d = np.array([np.cos(el) * np.cos(az), np.cos(el) * np.sin(az), -np.sin(el)])
    return RoomLook(
        kelvin=float(rng.uniform(3500.0, 6000.0)), main_level=float(rng.uniform(0.7, 1.0)),
        main_dir=(float(d[0]), float(d[1]), float(d[2])),
        fill_level=float(rng.uniform(0.1, 0.5)),
        fill_pos=(float(rng.uniform(0.2, 1.2)), float(rng.uniform(-1.0, 1.0)), float(rng.uniform(1.8, 2.4))),
        ambient=float(rng.uniform(0.15, 0.30)),
        table=TABLE_MATERIALS[int(rng.integers(len(TABLE_MATERIALS)))],
        wall=WALL_PAINTS[int(rng.integers(len(WALL_PAINTS)))],
        floor_tint=tuple(float(v) for v in rng.uniform(0.55, 1.0, 3)),  # type: ignore[arg-type]
    )


class RoomLooks:
    """Puts a :class:`RoomLook` on the table room of a compiled model, or the model's own room back.

    Args:
        model: the simulator's compiled model (``sim/world.xml`` with its ``tt_*`` names).
    """

    _TABLE_CENTRE = np.array([0.75, 0.0, 0.72])

    def __init__(self, model: mujoco.MjModel) -> None:
        self.model = model
        self._main = model.light("tt_window").id
        self._fill = model.light("tt_spot").id
        self._table = model.geom("tt_table_top").id
        self._back = model.geom("tt_wall_back").id
        self._sides = [model.geom("tt_wall_left").id, model.geom("tt_wall_right").id]
        self._floor_mat = model.material("tt_floor").id
        self._materials = {name: model.material(name).id for name in TABLE_MATERIALS}
        lights = [self._main, self._fill]
        self._saved = {
            "light_diffuse": model.light_diffuse[lights].copy(), "light_specular": model.light_specular[lights].copy(),
            "light_dir": model.light_dir[lights].copy(), "light_pos": model.light_pos[lights].copy(),
            "geom_matid": model.geom_matid[[self._table, self._back]].copy(),
            "geom_rgba": model.geom_rgba[[self._table, self._back, *self._sides]].copy(),
            "floor_rgba": model.mat_rgba[self._floor_mat].copy(),
        }
        self.look: RoomLook | None = None

    def restore(self) -> None:
        """The room as ``sim/world.xml`` describes it."""
        m, s = self.model, self._saved
        lights = [self._main, self._fill]
        m.light_diffuse[lights], m.light_specular[lights] = s["light_diffuse"], s["light_specular"]
        m.light_dir[lights], m.light_pos[lights] = s["light_dir"], s["light_pos"]
        m.geom_matid[[self._table, self._back]] = s["geom_matid"]
        m.geom_rgba[[self._table, self._back, *self._sides]] = s["geom_rgba"]
        m.mat_rgba[self._floor_mat] = s["floor_rgba"]
        self.look = None

    def apply(self, look: RoomLook) -> None:
        """Put ``look`` on the model, the headlight included (call it after the simulator has switched to the
        table room, which sets the room's own headlight)."""
        m = self.model
        rgb = kelvin_rgb(look.kelvin)
        m.light_diffuse[self._main] = look.main_level * rgb
        m.light_specular[self._main] = 0.2 * look.main_level * rgb
        m.light_dir[self._main] = look.main_dir
        m.light_diffuse[self._fill] = look.fill_level * kelvin_rgb(look.kelvin * 0.8)
        m.light_specular[self._fill] = 0.05
        m.light_pos[self._fill] = look.fill_pos
        to_table = self._TABLE_CENTRE - np.asarray(look.fill_pos)
        m.light_dir[self._fill] = to_table / np.linalg.norm(to_table)
        m.geom_matid[self._table] = self._materials[look.table]
        m.geom_matid[self._back] = -1
        for g in (self._back, *self._sides):
            m.geom_rgba[g] = (*look.wall, 1.0)
        m.mat_rgba[self._floor_mat] = (*look.floor_tint, 1.0)
        head = m.vis.headlight
        head.ambient[:] = look.ambient * rgb
        head.diffuse[:] = 1.2 * look.ambient * rgb
        self.look = look

"""The lab as MuJoCo draws it: the physics NAO's model with the floor, its markers, the foot
tags, the robot's shell and the lamps, for the rendered overhead webcam.

The physics model (:func:`nao_lab.model.mjcf.mjcf_from_params`) is taken as it is and given
what only a camera needs; no body or joint is added, so its ``qpos`` is the physics robot's:

- **Floor.** The physics floor plane, textured with the synthetic camera's procedural floor
  (:func:`~nao_lab.vision.render.floor_texture`, 4 mm texels, tinted alike).
- **Markers and foot tags.** Real tag36h11 bitmaps (:func:`~nao_lab.vision.tag36h11.tag_image`,
  quiet zone included) on thin boxes: the floor markers at the layout's poses, their paper
  0.5 mm thick; each foot tag at the feet file's pose on its foot (the ankle body), on top of
  a foot shell of the sole's outline that reaches up to the tag (a tag ahead of the toes on
  a plate from the sole's middle). A box's top face shows its
  2-D texture once, upright as seen from above (the image's top row toward +y of the box):
  the tag frame's convention (x right, y up on the print).
- **Body.** The physics geoms are crude floor-touching shapes (a tibia capsule that pierces
  the top of the foot, for one): they are hidden (geom group 3) and the links are drawn as
  visual shells (no contact) of NAO's proportions, the sole boxes kept. The legs and arms then
  hide the tags where the camera's ray meets them, as on a lab floor.
- **Lamps.** A ceiling spot above the walking area casts the shadows (MuJoCo's shadow map,
  :data:`SHADOW_MAP_SIZE`), a dimmer light fills them, and no headlight, whose light would
  follow the viewer.
"""

from __future__ import annotations

import xml.etree.ElementTree as ElementTree
from dataclasses import dataclass

import numpy as np

from nao_lab.model.mjcf import FLOOR_GEOM, FOOT_BODIES, SOLE_GEOMS, sole_box
from nao_lab.model.params import RobotParams
from nao_lab.vision.feet import FeetConfig
from nao_lab.vision.layout import MarkerLayout
from nao_lab.vision.render import floor_texture
from nao_lab.vision.tag36h11 import PRINTED_OVER_SIZE, tag_image

#: Texels per tag cell: 16 keeps every cell's edge sharp through MuJoCo's mipmaps at the
#: camera's ~1 px/mm.
TAG_TEXELS_PER_CELL = 16
#: Half thickness of a printed floor marker [m] (0.5 mm paper: its top 0.5 mm above the floor,
#: which moves its corners by < 0.3 mm on the floor as this camera sees them).
MARKER_HALF_THICKNESS_M = 0.00025
#: Half thickness of a foot tag's plate [m].
FOOT_TAG_HALF_THICKNESS_M = 0.0005
#: Half thickness of the plate that carries a foot tag ahead of the toes [m] (3 mm aluminium).
MOUNT_PLATE_HALF_THICKNESS_M = 0.0015
#: The synthetic camera's floor: texel size [m] and tint (red, green, blue).
FLOOR_TEXEL_M = 0.004
FLOOR_TINT_RGB = (1.10, 0.95, 0.80)
#: Geom group the physics shapes go to (MuJoCo's renderer shows groups 0-2).
HIDDEN_GROUP = 3
#: Visual group of the lab's additions (floor markers, foot tags and shells).
VISUAL_GROUP = 1
#: Visual group of the robot's shells (a view without the body hides it).
SHELL_GROUP = 2
#: Shadow map edge [texels].
SHADOW_MAP_SIZE = 4096

# NAO's shells, drawn only (link: geom attributes in the link's frame): thigh and tibia down to
# where the knee and ankle blocks begin, the ankle block itself behind the foot tag's quiet zone
_SHELL = 'rgba="0.92 0.92 0.94 1"'
_VISUAL_SHAPES = {
    "torso": ('type="box" pos="-0.01 0 0.03" size="0.045 0.07 0.09"',),
    "Head": ('type="sphere" pos="0 0 0.055" size="0.065"',),
    "LThigh": ('type="capsule" fromto="0 0 -0.01 0 0 -0.09" size="0.03"',),
    "RThigh": ('type="capsule" fromto="0 0 -0.01 0 0 -0.09" size="0.03"',),
    "LTibia": ('type="capsule" fromto="0 0 -0.01 0 0 -0.05" size="0.024"',),
    "RTibia": ('type="capsule" fromto="0 0 -0.01 0 0 -0.05" size="0.024"',),
    "LBicep": ('type="capsule" fromto="0.01 0 0 0.09 0 0" size="0.022"',),
    "RBicep": ('type="capsule" fromto="0.01 0 0 0.09 0 0" size="0.022"',),
    "LForeArm": ('type="capsule" fromto="0 0 0 0.1 0 0" size="0.02"',),
    "RForeArm": ('type="capsule" fromto="0 0 0 0.1 0 0" size="0.02"',),
}


@dataclass(frozen=True)
class Lamp:
    """One light of the lab (MuJoCo's light element).

    Attributes:
        pos_m: Where it hangs [m].
        dir: The direction it shines (normalised by MuJoCo).
        diffuse: Diffuse intensity, per channel [0..1].
        ambient: Ambient intensity, per channel [0..1].
        cutoff_deg: Half angle of the spot's cone [deg].
        castshadow: Whether it casts shadows.
    """

    pos_m: tuple[float, float, float]
    dir: tuple[float, float, float]
    diffuse: float
    ambient: float
    cutoff_deg: float
    castshadow: bool

    def to_dict(self) -> dict:
        return {
            "pos_m": list(self.pos_m),
            "dir": list(self.dir),
            "diffuse": self.diffuse,
            "ambient": self.ambient,
            "cutoff_deg": self.cutoff_deg,
            "castshadow": self.castshadow,
        }


#: The lab's lamps: a ceiling spot beyond the path's end, to its side, and a fill light from the
#: far side. The robot walks toward the spot, so its shadow falls behind and beside it and never
#: over the tags ahead of its toes; a spot above the path's middle laid the torso's and head's
#: shadow over them once the robot had passed under it (the tags lost at 20 s of 30).
LAMPS = (
    Lamp(pos_m=(1.6, -0.4, 2.6), dir=(-0.4, 0.15, -1.0), diffuse=0.62, ambient=0.28, cutoff_deg=60.0, castshadow=True),
    Lamp(pos_m=(0.6, 1.5, 2.0), dir=(0.0, -0.6, -1.0), diffuse=0.12, ambient=0.0, cutoff_deg=80.0, castshadow=False),
)


def _png(image: np.ndarray) -> bytes:
    import cv2

    ok, encoded = cv2.imencode(".png", image)
    if not ok:
        raise RuntimeError("PNG encoding failed")
    return encoded.tobytes()


def _vec(values) -> str:
    return " ".join(f"{float(v):.9g}" for v in values)


def _quat_wxyz(rotation: np.ndarray) -> np.ndarray:
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(rotation).as_quat()
    return np.array([w, x, y, z])


def floor_texture_rgb(seed: int) -> np.ndarray:
    """The synthetic camera's floor texture of ``seed`` as an RGB image (uint8)."""
    gray = floor_texture(seed)
    return np.clip(gray[..., None] * np.asarray(FLOOR_TINT_RGB, dtype=np.float32) * 255.0 + 0.5, 0, 255).astype(np.uint8)


def tag_texture(tag_id: int) -> np.ndarray:
    """The printed tag ``tag_id`` with its quiet zone, as an RGB texture (uint8)."""
    gray = tag_image(tag_id, TAG_TEXELS_PER_CELL)
    return np.repeat(gray[..., None], 3, axis=2)


def _sub(parent: ElementTree.Element, tag: str, **attributes: str) -> ElementTree.Element:
    return ElementTree.SubElement(parent, tag, {key.rstrip("_"): value for key, value in attributes.items()})


def _geom_attributes(text: str) -> dict[str, str]:
    element = ElementTree.fromstring(f"<geom {text}/>")
    return dict(element.attrib)


def render_model_xml(
    robot_mjcf: str,
    params: RobotParams,
    layout: MarkerLayout,
    feet: FeetConfig,
    floor_seed: int,
    render_size: tuple[int, int],
    lamps: tuple[Lamp, ...] = LAMPS,
) -> tuple[str, dict[str, bytes]]:
    """The render model's MJCF and its assets (PNG textures by file name).

    Args:
        robot_mjcf: The physics robot's MJCF (its qpos layout is kept).
        params: The robot's parameter table (the soles' outline and height).
        layout: The floor markers.
        feet: The foot tags.
        floor_seed: Seed of the floor texture.
        render_size: (width, height) of the largest frame rendered [px].
        lamps: The lights.
    """
    root = ElementTree.fromstring(robot_mjcf)
    visual = root.find("visual")
    if visual is None:
        visual = _sub(root, "visual")
    for child in list(visual):
        visual.remove(child)
    _sub(visual, "global", offwidth=str(int(render_size[0])), offheight=str(int(render_size[1])))
    _sub(visual, "quality", shadowsize=str(SHADOW_MAP_SIZE), offsamples="4")
    _sub(visual, "headlight", ambient="0 0 0", diffuse="0 0 0", specular="0 0 0", active="0")
    _sub(visual, "map", znear="0.02", zfar="30")
    assets: dict[str, bytes] = {"floor.png": _png(floor_texture_rgb(floor_seed)[..., ::-1])}
    asset = _sub(root, "asset")
    tile_m = FLOOR_TEXEL_M * floor_texture(floor_seed).shape[0]
    _sub(asset, "texture", name="floor", type="2d", file="floor.png")
    _sub(
        asset,
        "material",
        name="floor",
        texture="floor",
        texrepeat=_vec((1.0 / tile_m, 1.0 / tile_m)),
        texuniform="true",
        specular="0.05",
        shininess="0.1",
        reflectance="0",
    )
    _sub(asset, "material", name="shell", specular="0.3", shininess="0.3", rgba="0.92 0.92 0.94 1")
    _sub(asset, "material", name="foot", specular="0.1", shininess="0.2", rgba="0.72 0.72 0.74 1")
    tag_ids = sorted({m.tag_id for m in layout.all_markers} | {f.tag_id for f in feet.feet})
    for tag_id in tag_ids:
        assets[f"tag{tag_id}.png"] = _png(tag_texture(tag_id))
        _sub(asset, "texture", name=f"tag{tag_id}", type="2d", file=f"tag{tag_id}.png")
        _sub(asset, "material", name=f"tag{tag_id}", texture=f"tag{tag_id}", specular="0", shininess="0", reflectance="0")

    worldbody = root.find("worldbody")
    assert worldbody is not None
    for light in worldbody.findall("light"):
        worldbody.remove(light)
    for index, lamp in enumerate(lamps):
        light = ElementTree.Element(
            "light",
            {
                "name": f"lamp{index}",
                "pos": _vec(lamp.pos_m),
                "dir": _vec(lamp.dir),
                "diffuse": _vec((lamp.diffuse,) * 3),
                "ambient": _vec((lamp.ambient,) * 3),
                "specular": "0.1 0.1 0.1",
                "cutoff": f"{lamp.cutoff_deg:.9g}",
                "exponent": "1",
                "attenuation": "1 0 0",
                "castshadow": "true" if lamp.castshadow else "false",
            },
        )
        worldbody.insert(index, light)
    no_contact = {"contype": "0", "conaffinity": "0", "group": str(VISUAL_GROUP)}
    for geom in root.iter("geom"):
        name = geom.get("name", "")
        if name == FLOOR_GEOM:
            geom.set("material", "floor")
            geom.attrib.pop("rgba", None)
            geom.set("size", "0 0 0.05")
        elif name not in SOLE_GEOMS.values():
            geom.set("group", str(HIDDEN_GROUP))
    for marker in layout.all_markers:
        transform = marker.transform_tag_to_world
        half = 0.5 * marker.size_m * PRINTED_OVER_SIZE
        position = transform[:3, 3] + np.array([0.0, 0.0, MARKER_HALF_THICKNESS_M])
        _sub(
            worldbody,
            "geom",
            name=f"marker{marker.tag_id}",
            type="box",
            size=_vec((half, half, MARKER_HALF_THICKNESS_M)),
            pos=_vec(position),
            quat=_vec(_quat_wxyz(transform[:3, :3])),
            material=f"tag{marker.tag_id}",
            **no_contact,
        )
    bodies = {body.get("name"): body for body in root.iter("body")}
    for link, shapes in _VISUAL_SHAPES.items():
        if link in bodies:
            for index, shape in enumerate(shapes):
                _sub(bodies[link], "geom", name=f"{link}_shell{index}", material="shell", **_geom_attributes(shape), **dict(no_contact, group=str(SHELL_GROUP)))
    for foot in feet.feet:
        ankle = bodies[FOOT_BODIES[foot.side]]
        sole_in_ankle = np.eye(4)
        sole_in_ankle[2, 3] = -params.sole_below_ankle_m
        tag_in_ankle = sole_in_ankle @ foot.transform_tag_to_sole
        # the foot's shell: the sole box's outline, from its top up to just under the tag
        centre, half = sole_box(params, foot.side)
        bottom_m, top_m = centre[2] + half[2], tag_in_ankle[2, 3] - 2 * FOOT_TAG_HALF_THICKNESS_M
        if top_m > bottom_m:
            _sub(
                ankle,
                "geom",
                name=f"{foot.side}_foot_shell",
                type="box",
                size=_vec((half[0], half[1], 0.5 * (top_m - bottom_m))),
                pos=_vec((centre[0], centre[1], 0.5 * (top_m + bottom_m))),
                material="foot",
                **no_contact,
            )
        half_tag = 0.5 * foot.size_m * PRINTED_OVER_SIZE
        front_m = centre[0] + half[0]
        if tag_in_ankle[0, 3] - half_tag > front_m:
            # a tag ahead of the toes (where the crouched legs do not hide it) rides on a plate
            # screwed to the top of the foot: from the sole's middle to the tag's far edge
            plate_top_m = tag_in_ankle[2, 3] - 2 * FOOT_TAG_HALF_THICKNESS_M
            back_m, ahead_m = centre[0], tag_in_ankle[0, 3] + half_tag
            _sub(
                ankle,
                "geom",
                name=f"{foot.side}_tag_plate",
                type="box",
                size=_vec((0.5 * (ahead_m - back_m), half_tag, MOUNT_PLATE_HALF_THICKNESS_M)),
                pos=_vec((0.5 * (ahead_m + back_m), tag_in_ankle[1, 3], plate_top_m - MOUNT_PLATE_HALF_THICKNESS_M)),
                material="foot",
                **no_contact,
            )
        _sub(
            ankle,
            "geom",
            name=foot_tag_geom(foot.side),
            type="box",
            size=_vec((half_tag, half_tag, FOOT_TAG_HALF_THICKNESS_M)),
            pos=_vec(tag_in_ankle[:3, 3] - np.array([0.0, 0.0, FOOT_TAG_HALF_THICKNESS_M]) @ tag_in_ankle[:3, :3].T),
            quat=_vec(_quat_wxyz(tag_in_ankle[:3, :3])),
            material=f"tag{foot.tag_id}",
            **no_contact,
        )
    return ElementTree.tostring(root, encoding="unicode"), assets


def foot_tag_geom(side: str) -> str:
    """Name of the ``side`` foot tag's geom in the render model."""
    return f"{side}_foot_tag"

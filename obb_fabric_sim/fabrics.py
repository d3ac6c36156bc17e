"""The paper's fabrics (Table I, section V) as simulation inputs, in SI units.

Table I gives thickness T, area density rho and bending stiffness M (mN*mm, read as a bending
rigidity per unit width: 1 mN*mm = 1e-6 N*m). Sizes are the paper's: M (280 x 415 mm, fabric A
in V-A), L (280 x 440 mm), S (280 x 390 mm) and the T-shirt front panel of fabric D
(335 x 450 mm, V-C4); every height includes the clamped part. The paper gives no in-plane
stiffness; `stretch_stiffness` and `shear_stiffness` are the twin's choices (woven fabrics are
stiff in the warp and weft and soft in shear; the knitted D stretches more).
"""

from dataclasses import dataclass, replace

from obb_fabric.cell_geometry import FABRIC_SIZES as SIZES

#: The T-shirt front panel (fabric D) of the 3D experiment, width x height [m] (V-C4).
TSHIRT_SIZE = (0.335, 0.450)


@dataclass(frozen=True)
class FabricSpec:
    """Mechanical properties and size of one rectangular fabric piece (SI units)."""

    name: str
    #: Width (along the clamped edge) and height (hanging, including the clamped part) [m].
    width: float
    height: float
    #: Thickness [m].
    thickness: float
    #: Mass per area [kg/m^2].
    area_density: float
    #: Bending rigidity per unit width [N*m] (Table I's M in mN*mm times 1e-6).
    bending_rigidity: float
    #: In-plane tensile and shear stiffness per unit width [N/m] (twin's choice, not in Table I).
    stretch_stiffness: float = 500.0
    shear_stiffness: float = 20.0

    @property
    def mass(self) -> float:
        """Mass of the whole piece [kg]."""
        return self.area_density * self.width * self.height

    def with_size(self, size: str) -> 'FabricSpec':
        """Return the same fabric cut to one of the paper's sizes 'M', 'L' or 'S'."""
        width, height = SIZES[size]
        return replace(self, name=f'{self.name}-{size}', width=width, height=height)


_WIDTH, _HEIGHT = SIZES['M']
#: Table I of the paper, all cut to size M (the size of the 2D experiments).
FABRICS = {
    'A': FabricSpec('A', _WIDTH, _HEIGHT, 0.08e-3, 0.05, 3.45e-6),
    'B': FabricSpec('B', _WIDTH, _HEIGHT, 0.36e-3, 0.16, 4.50e-6),
    'C': FabricSpec('C', _WIDTH, _HEIGHT, 0.32e-3, 0.13, 5.81e-6),
    'D': FabricSpec('D', _WIDTH, _HEIGHT, 0.44e-3, 0.15, 2.16e-6, stretch_stiffness=150.0,
                    shear_stiffness=10.0),
}
FABRICS['tshirt'] = replace(FABRICS['D'], name='tshirt', width=TSHIRT_SIZE[0],
                            height=TSHIRT_SIZE[1])


def fabric_by_name(name: str) -> FabricSpec:
    """Look a fabric up by 'A'..'D' or 'tshirt', optionally with a size suffix ('B-L')."""
    base, _, size = name.partition('-')
    if base not in FABRICS:
        raise ValueError(f'unknown fabric {name!r}: expected one of {sorted(FABRICS)}')
    spec = FABRICS[base]
    if not size:
        return spec
    if size not in SIZES:
        raise ValueError(f'unknown fabric size {size!r}: expected one of {sorted(SIZES)}')
    return spec.with_size(size)

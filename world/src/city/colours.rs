//! Named colours.
//!
//! Instructions name things by colour ("the red water tower"), so every colour an instance is
//! described by has a name. Surfaces and buildings use muted, realistic tones; catalogue objects
//! use saturated colours far from those, so that a 64x64 camera can pick them out against
//! concrete, glass and grass.

/// A colour name and its sRGB albedo.
pub type Named = (&'static str, [u8; 3]);

// Saturated object colours.
pub const RED: Named = ("red", [205, 35, 35]);
pub const ORANGE: Named = ("orange", [240, 125, 20]);
pub const YELLOW: Named = ("yellow", [245, 205, 30]);
pub const GREEN: Named = ("green", [40, 165, 60]);
pub const LIME: Named = ("lime", [150, 210, 40]);
pub const TEAL: Named = ("teal", [20, 160, 155]);
pub const BLUE: Named = ("blue", [30, 85, 210]);
pub const NAVY: Named = ("navy", [25, 40, 110]);
pub const PURPLE: Named = ("purple", [135, 55, 180]);
pub const PINK: Named = ("pink", [240, 110, 180]);
pub const WHITE: Named = ("white", [240, 240, 240]);
pub const BLACK: Named = ("black", [28, 28, 30]);
pub const SILVER: Named = ("silver", [185, 190, 198]);
pub const BROWN: Named = ("brown", [125, 75, 35]);
pub const GOLD: Named = ("gold", [212, 175, 55]);
pub const BRONZE: Named = ("bronze", [150, 100, 50]);

// Foliage: trees read as trees first, so their palettes stay within greens and autumn tones.
pub const LEAF_GREEN: Named = ("green", [60, 140, 45]);
pub const DARK_GREEN: Named = ("dark green", [30, 90, 40]);
pub const LIGHT_GREEN: Named = ("light green", [130, 190, 70]);
pub const AUTUMN_RED: Named = ("red", [180, 45, 30]);
pub const AUTUMN_ORANGE: Named = ("orange", [220, 120, 30]);
pub const AUTUMN_YELLOW: Named = ("yellow", [220, 190, 50]);

/// Unnamed detail colours used inside object models (tyres, windows, trunks, stone).
pub mod detail {
    pub const TYRE: [u8; 3] = [25, 25, 25];
    pub const WINDOW: [u8; 3] = [60, 80, 100];
    pub const METAL: [u8; 3] = [140, 145, 150];
    pub const DARK_METAL: [u8; 3] = [70, 72, 76];
    pub const WOOD: [u8; 3] = [120, 80, 45];
    pub const TRUNK: [u8; 3] = [95, 65, 40];
    pub const BIRCH_BARK: [u8; 3] = [225, 222, 210];
    pub const STONE: [u8; 3] = [170, 168, 160];
    pub const WATER: [u8; 3] = [60, 130, 200];
    pub const LAMP: [u8; 3] = [255, 240, 170];
    pub const SIGNAL_RED: [u8; 3] = [230, 20, 20];
    pub const SIGNAL_AMBER: [u8; 3] = [250, 170, 0];
    pub const SIGNAL_GREEN: [u8; 3] = [20, 200, 60];
    pub const CANVAS: [u8; 3] = [235, 232, 220];
}

/// Masonry and render facades.
pub const FACADES: &[Named] = &[
    ("concrete grey", [158, 158, 152]),
    ("light grey", [192, 190, 184]),
    ("beige", [206, 190, 160]),
    ("sandstone", [196, 172, 132]),
    ("brick red", [150, 72, 56]),
    ("dark brick", [108, 56, 46]),
    ("cream", [228, 218, 192]),
    ("off-white", [226, 226, 222]),
    ("charcoal", [82, 84, 88]),
];

/// Curtain-wall facades, favoured by tall towers.
pub const GLASS_FACADES: &[Named] = &[
    ("glass blue", [104, 136, 164]),
    ("dark glass", [66, 82, 98]),
    ("teal glass", [90, 140, 140]),
    ("bronze glass", [130, 110, 85]),
];

/// Painted render for the low houses of the park town.
pub const HOUSE_FACADES: &[Named] = &[
    ("off-white", [232, 230, 224]),
    ("cream", [232, 220, 190]),
    ("pale yellow", [232, 214, 140]),
    ("light blue", [160, 190, 212]),
    ("salmon", [220, 150, 125]),
    ("beige", [206, 190, 160]),
    ("brick red", [150, 72, 56]),
];

/// Corrugated cladding for harbour warehouses.
pub const WAREHOUSE_FACADES: &[Named] = &[
    ("steel blue", [96, 116, 136]),
    ("rust red", [150, 70, 50]),
    ("light grey", [192, 190, 184]),
    ("sand", [200, 185, 150]),
    ("slate", [110, 115, 125]),
];

/// Pitched-roof tiles (unnamed: instances are named by their facade).
pub const ROOF_TILES: &[[u8; 3]] = &[[165, 80, 55], [80, 84, 92], [110, 70, 50], [60, 60, 64]];

// Ground surfaces.
pub const GROUND: Named = ("grey", [148, 148, 142]);
pub const ASPHALT: Named = ("dark grey", [58, 58, 62]);
pub const GRASS: Named = ("green", [92, 150, 70]);
pub const LAWN: Named = ("light green", [118, 165, 84]);
pub const PAVING: Named = ("sand", [200, 188, 160]);
pub const QUAY: Named = ("grey", [128, 126, 120]);
pub const WATER: Named = ("blue", [40, 90, 150]);

/// `c` scaled by `f` (darker below 1), saturating.
pub fn shade(c: [u8; 3], f: f32) -> [u8; 3] {
    c.map(|v| (v as f32 * f).round().clamp(0.0, 255.0) as u8)
}

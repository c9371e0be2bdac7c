//! The paper's ten task objects as rigid primitives with mass, friction and,
//! for the compliant ones, a stiffness and a crush threshold.
//!
//! Sizes are those of the real objects (toy fruit, kitchen tools, a hen's
//! egg); masses are typical. Each object's frame sits at its centre; it rests
//! on the table with its frame at `rest_height_m` and its local axes as
//! listed (elongated objects lie along world x).

use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

/// A primitive in its object's frame. Capsules and cylinders run along the
/// local z axis.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Primitive {
    Ball { radius_m: f64 },
    Cuboid { half_m: [f64; 3] },
    Capsule { half_length_m: f64, radius_m: f64 },
    Cylinder { half_length_m: f64, radius_m: f64 },
}

/// One part of an object: a primitive at a pose in the object frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Part {
    pub primitive: Primitive,
    pub part_in_object: Isometry3<f64>,
}

/// The objects of the paper's tasks.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum ObjectKind {
    Mango,
    Starfruit,
    Guava,
    IceCreamScoop,
    Tongs,
    Marker,
    SoftCookie,
    BriocheBun,
    StackedCups,
    Egg,
}

/// Everything the world needs to simulate one object.
#[derive(Clone, Debug, PartialEq)]
pub struct ObjectSpec {
    pub kind: ObjectKind,
    pub parts: Vec<Part>,
    pub mass_kg: f64,
    /// Coulomb friction against the table and other objects.
    pub friction: f64,
    /// Coulomb friction against the hand's silicone finger pads.
    pub pad_friction: f64,
    /// Surface stiffness at a contact (N/m); rigid objects use the finger
    /// pad's stiffness alone.
    pub stiffness_n_per_m: Option<f64>,
    /// A contact normal force above this crushes the object (an event).
    pub crush_force_n: Option<f64>,
    /// Height of the object frame above the table when resting.
    pub rest_height_m: f64,
    /// Orientation at rest (object frame in the world).
    pub rest_rotation: UnitQuaternion<f64>,
    /// Half extent across the grasp.
    pub grasp_radius_m: f64,
    /// sRGB colour for rendering.
    pub color_rgb: [u8; 3],
}

impl ObjectKind {
    pub const ALL: [ObjectKind; 10] = [
        ObjectKind::Mango,
        ObjectKind::Starfruit,
        ObjectKind::Guava,
        ObjectKind::IceCreamScoop,
        ObjectKind::Tongs,
        ObjectKind::Marker,
        ObjectKind::SoftCookie,
        ObjectKind::BriocheBun,
        ObjectKind::StackedCups,
        ObjectKind::Egg,
    ];

    pub fn name(self) -> &'static str {
        match self {
            Self::Mango => "mango",
            Self::Starfruit => "starfruit",
            Self::Guava => "guava",
            Self::IceCreamScoop => "ice_cream_scoop",
            Self::Tongs => "tongs",
            Self::Marker => "marker",
            Self::SoftCookie => "soft_cookie",
            Self::BriocheBun => "brioche_bun",
            Self::StackedCups => "stacked_cups",
            Self::Egg => "egg",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        let n = name.replace('-', "_");
        Self::ALL.into_iter().find(|k| k.name() == n)
    }

    /// Objects whose contact stiffness and crush threshold matter.
    pub fn is_compliant(self) -> bool {
        matches!(self, Self::SoftCookie | Self::BriocheBun | Self::Egg)
    }

    /// The spec of one body. Stacked cups are three bodies: see
    /// [`ObjectKind::bodies`].
    pub fn spec(self) -> ObjectSpec {
        let lying =
            UnitQuaternion::from_axis_angle(&Vector3::y_axis(), std::f64::consts::FRAC_PI_2);
        let upright = UnitQuaternion::identity();
        let at = |x: f64, y: f64, z: f64| {
            Isometry3::from_parts(Translation3::new(x, y, z), UnitQuaternion::identity())
        };
        let one = |p: Primitive| {
            vec![Part {
                primitive: p,
                part_in_object: Isometry3::identity(),
            }]
        };
        match self {
            // A toy mango: 11 cm × 7 cm, foam-filled plastic.
            Self::Mango => ObjectSpec {
                kind: self,
                parts: one(Primitive::Capsule {
                    half_length_m: 0.02,
                    radius_m: 0.034,
                }),
                mass_kg: 0.12,
                friction: 0.6,
                pad_friction: 1.0,
                stiffness_n_per_m: None,
                crush_force_n: None,
                rest_height_m: 0.034,
                rest_rotation: lying,
                grasp_radius_m: 0.034,
                color_rgb: [240, 170, 40],
            },
            // Five ribs around the long axis.
            Self::Starfruit => {
                let parts = (0..5)
                    .map(|i| {
                        let a = f64::from(i) * std::f64::consts::TAU / 5.0;
                        let rot = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), a);
                        let offset = rot * Vector3::new(0.014, 0.0, 0.0);
                        Part {
                            primitive: Primitive::Cuboid {
                                half_m: [0.014, 0.006, 0.05],
                            },
                            part_in_object: Isometry3::from_parts(Translation3::from(offset), rot),
                        }
                    })
                    .collect();
                ObjectSpec {
                    kind: self,
                    parts,
                    mass_kg: 0.09,
                    friction: 0.5,
                    pad_friction: 0.9,
                    stiffness_n_per_m: None,
                    crush_force_n: None,
                    rest_height_m: 0.026,
                    rest_rotation: lying,
                    grasp_radius_m: 0.028,
                    color_rgb: [230, 210, 60],
                }
            }
            Self::Guava => ObjectSpec {
                kind: self,
                parts: one(Primitive::Ball { radius_m: 0.032 }),
                mass_kg: 0.10,
                friction: 0.6,
                pad_friction: 1.0,
                stiffness_n_per_m: None,
                crush_force_n: None,
                rest_height_m: 0.032,
                rest_rotation: upright,
                grasp_radius_m: 0.032,
                color_rgb: [150, 200, 80],
            },
            // Handle along local x with the bowl at its end; both rest on the table.
            Self::IceCreamScoop => ObjectSpec {
                kind: self,
                parts: vec![
                    Part {
                        primitive: Primitive::Cuboid {
                            half_m: [0.06, 0.01, 0.008],
                        },
                        part_in_object: at(0.0, 0.0, 0.0),
                    },
                    Part {
                        primitive: Primitive::Ball { radius_m: 0.022 },
                        part_in_object: at(0.078, 0.0, 0.014),
                    },
                ],
                mass_kg: 0.09,
                friction: 0.5,
                pad_friction: 0.8,
                stiffness_n_per_m: None,
                crush_force_n: None,
                rest_height_m: 0.008,
                rest_rotation: upright,
                grasp_radius_m: 0.010,
                color_rgb: [190, 190, 200],
            },
            // Two arms joined at the hinge end, lying flat.
            Self::Tongs => ObjectSpec {
                kind: self,
                parts: vec![
                    Part {
                        primitive: Primitive::Cuboid {
                            half_m: [0.09, 0.006, 0.008],
                        },
                        part_in_object: at(0.0, 0.016, 0.0),
                    },
                    Part {
                        primitive: Primitive::Cuboid {
                            half_m: [0.09, 0.006, 0.008],
                        },
                        part_in_object: at(0.0, -0.016, 0.0),
                    },
                    Part {
                        primitive: Primitive::Cuboid {
                            half_m: [0.008, 0.022, 0.008],
                        },
                        part_in_object: at(-0.09, 0.0, 0.0),
                    },
                ],
                mass_kg: 0.08,
                friction: 0.45,
                pad_friction: 0.8,
                stiffness_n_per_m: None,
                crush_force_n: None,
                rest_height_m: 0.008,
                rest_rotation: upright,
                grasp_radius_m: 0.022,
                color_rgb: [60, 60, 70],
            },
            Self::Marker => ObjectSpec {
                kind: self,
                parts: one(Primitive::Capsule {
                    half_length_m: 0.055,
                    radius_m: 0.009,
                }),
                mass_kg: 0.015,
                friction: 0.45,
                pad_friction: 0.9,
                stiffness_n_per_m: None,
                crush_force_n: None,
                rest_height_m: 0.009,
                rest_rotation: lying,
                grasp_radius_m: 0.009,
                color_rgb: [30, 90, 220],
            },
            // A soft-baked cookie: yields under a pinch, breaks past ~4 N.
            Self::SoftCookie => ObjectSpec {
                kind: self,
                parts: one(Primitive::Cylinder {
                    half_length_m: 0.007,
                    radius_m: 0.035,
                }),
                mass_kg: 0.03,
                friction: 0.7,
                pad_friction: 1.0,
                stiffness_n_per_m: Some(900.0),
                crush_force_n: Some(4.0),
                rest_height_m: 0.007,
                rest_rotation: upright,
                grasp_radius_m: 0.007,
                color_rgb: [200, 150, 90],
            },
            // A brioche bun: very soft; squashed for good past ~7 N.
            Self::BriocheBun => ObjectSpec {
                kind: self,
                parts: one(Primitive::Cylinder {
                    half_length_m: 0.025,
                    radius_m: 0.045,
                }),
                mass_kg: 0.06,
                friction: 0.8,
                pad_friction: 1.2,
                stiffness_n_per_m: Some(350.0),
                crush_force_n: Some(7.0),
                rest_height_m: 0.025,
                rest_rotation: upright,
                grasp_radius_m: 0.045,
                color_rgb: [210, 140, 60],
            },
            // One cup of the stack (see `bodies`): grasped at the bottom cup.
            Self::StackedCups => ObjectSpec {
                kind: self,
                parts: one(Primitive::Cylinder {
                    half_length_m: 0.03,
                    radius_m: 0.034,
                }),
                mass_kg: 0.025,
                friction: 0.5,
                pad_friction: 0.9,
                stiffness_n_per_m: Some(2500.0),
                crush_force_n: None,
                rest_height_m: 0.03,
                rest_rotation: upright,
                grasp_radius_m: 0.034,
                color_rgb: [220, 60, 60],
            },
            // A hen's egg, 57 × 44 mm; the shell cracks past ~6 N at one contact
            // (a gentle-grasp threshold; the quasi-static crush of a real shell is higher).
            Self::Egg => ObjectSpec {
                kind: self,
                parts: one(Primitive::Capsule {
                    half_length_m: 0.007,
                    radius_m: 0.022,
                }),
                mass_kg: 0.06,
                friction: 0.5,
                pad_friction: 0.8,
                stiffness_n_per_m: Some(8000.0),
                crush_force_n: Some(6.0),
                rest_height_m: 0.022,
                rest_rotation: lying,
                grasp_radius_m: 0.022,
                color_rgb: [245, 235, 215],
            },
        }
    }

    /// The bodies of an object at rest, frames in the world given the table
    /// position (x, y) of the first: one body for most, three stacked cups.
    pub fn bodies(self, x_m: f64, y_m: f64) -> Vec<(ObjectSpec, Isometry3<f64>)> {
        self.bodies_turned(x_m, y_m, 0.0)
    }

    /// [`ObjectKind::bodies`] turned by `yaw_rad` about world z (each body
    /// about its own vertical axis: the stack stays a stack).
    pub fn bodies_turned(
        self,
        x_m: f64,
        y_m: f64,
        yaw_rad: f64,
    ) -> Vec<(ObjectSpec, Isometry3<f64>)> {
        let spec = self.spec();
        let turn = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw_rad);
        let n = if self == Self::StackedCups { 3 } else { 1 };
        let h = 2.0 * spec.rest_height_m;
        (0..n)
            .map(|i| {
                let z = spec.rest_height_m + h * f64::from(i);
                let pose = Isometry3::from_parts(
                    Translation3::new(x_m, y_m, z),
                    turn * spec.rest_rotation,
                );
                let mut s = spec.clone();
                if i > 0 {
                    // Upper cups take a lighter shade so they can be told apart.
                    s.color_rgb = [230, 110 + 40 * i as u8, 90];
                }
                (s, pose)
            })
            .collect()
    }
}

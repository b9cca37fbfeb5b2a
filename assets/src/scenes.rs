//! `scenes.json`: the built-in scene descriptors.

use crate::json::f;
use crate::props::tablet_offset;
use crate::skeleton::Skeleton;
use glam::Vec3;
use serde::Serialize;

#[derive(Serialize)]
pub struct Transform {
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
}

#[derive(Serialize)]
pub struct Prop {
    pub asset: &'static str,
    pub joint: &'static str,
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
    pub part: &'static str,
}

#[derive(Serialize)]
pub struct Observer {
    pub position: [f64; 3],
    pub target: [f64; 3],
    pub up: [f64; 3],
    pub fov_y_deg: f64,
}

#[derive(Serialize)]
pub struct Lighting {
    pub enabled: bool,
    pub ambient: f64,
    pub tau: f64,
}

#[derive(Serialize)]
pub struct Scene {
    pub name: &'static str,
    pub description: &'static str,
    pub character: &'static str,
    pub environment: &'static str,
    pub character_transform: Transform,
    pub props: Vec<Prop>,
    pub observer: Observer,
    pub lighting: Lighting,
}

fn v3(v: Vec3) -> [f64; 3] {
    [f(v.x), f(v.y), f(v.z)]
}

pub fn scenes(sk: &Skeleton) -> Vec<Scene> {
    let (t, r) = tablet_offset(sk);
    let tablet = || Prop {
        asset: "tablet.glb",
        joint: "hand_r",
        translation: v3(t),
        rotation: [f(r.x), f(r.y), f(r.z), f(r.w)],
        part: "tablet",
    };
    let identity = || Transform {
        translation: [0.0; 3],
        rotation: [0.0, 0.0, 0.0, 1.0],
    };
    let observer = |p: [f32; 3], tg: [f32; 3]| Observer {
        position: v3(Vec3::from(p)),
        target: v3(Vec3::from(tg)),
        up: [0.0, 1.0, 0.0],
        fov_y_deg: 50.0,
    };
    let default_obs = || observer([0.0, 1.5, 3.2], [0.0, 1.25, 0.0]);
    let lit = || Lighting {
        enabled: true,
        ambient: 0.15,
        tau: 0.0,
    };
    vec![
        Scene {
            name: "open_room",
            description: "The character in a large open room (floor 10 x 10 m, walls at 5 m), a sun and a fill light.",
            character: "character.glb",
            environment: "env_open_room.glb",
            character_transform: identity(),
            props: vec![],
            observer: default_obs(),
            lighting: lit(),
        },
        Scene {
            name: "pillar",
            description: "The open room with a 0.35 x 2.6 x 0.35 m pillar between the observer and the raised right hand of wave_right: it hides about half of the hand and none of the head.",
            character: "character.glb",
            environment: "env_pillar.glb",
            character_transform: identity(),
            props: vec![],
            observer: default_obs(),
            lighting: lit(),
        },
        Scene {
            name: "fence",
            description: "The open room with a fence of 12 vertical bars (4 cm wide, 12 cm apart, 2 m tall) at z = 1 between the character and the observer.",
            character: "character.glb",
            environment: "env_fence.glb",
            character_transform: identity(),
            props: vec![],
            observer: default_obs(),
            lighting: lit(),
        },
        Scene {
            name: "dim_room",
            description: "A closed 5 x 3 x 5 m dark room lit only by one point lamp at (1.2, 2.2, 0.8): shadowed parts fall below the luminance threshold.",
            character: "character.glb",
            environment: "env_dim_room.glb",
            character_transform: identity(),
            props: vec![],
            observer: default_obs(),
            lighting: Lighting { enabled: true, ambient: 0.03, tau: 0.05 },
        },
        Scene {
            name: "office",
            description: "An office: the character is a clerk behind a row of desks, seen from the customer space; standing figures partly occlude the clerk.",
            character: "character.glb",
            environment: "env_office.glb",
            character_transform: identity(),
            props: vec![],
            observer: observer([0.0, 1.6, 4.0], [0.0, 1.25, 0.0]),
            lighting: lit(),
        },
        Scene {
            name: "show_tablet",
            description: "The open room with a tablet held flat in the right hand (prop part `tablet`), for showing an object to the observer.",
            character: "character.glb",
            environment: "env_open_room.glb",
            character_transform: identity(),
            props: vec![tablet()],
            observer: default_obs(),
            lighting: lit(),
        },
    ]
}

pub fn scenes_json(sk: &Skeleton) -> Vec<u8> {
    let mut v = serde_json::to_vec_pretty(&scenes(sk)).expect("serialize scenes");
    v.push(b'\n');
    v
}

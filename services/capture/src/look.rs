//! How the simulated camera sees a scenario: the `[look]` table of a scenario file.
//!
//! A look is a preset plus explicit fields over it. It sets, per kind of surface, how much
//! texture it carries (`contrast`), how coarse it is (`scale`), its material and colour;
//! the light (ambient and one directional source); and what the camera does to the image
//! (exposure gain, auto-exposure drift, read and shot noise, a left/right gain mismatch,
//! vignetting, motion blur). A scenario without `[look]` is the preset `textured`, which
//! renders bit for bit as the renderer did before looks existed: every surface fully
//! textured, the fixed light, an ideal noiseless camera.
//!
//! # Presets
//!
//! Surfaces are `contrast / scale / material` (`m` matte). `realistic` is a typical painted
//! room; `plain` makes walls, doors and boxes plain paint (no texture at all); `dim` is
//! `realistic` with a third of the light and the exposure gain to make up for it, so the
//! noise is high. The floor keeps enough texture in every preset for stereo to see it (the
//! stack stops when it cannot see the floor).
//!
//! | field | textured | realistic | plain | dim |
//! |---|---|---|---|---|
//! | `surfaces.floor` | 1 / 1 / m | 0.45 / 1.5 / m | 0.45 / 1.5 / m | 0.45 / 1.5 / m |
//! | `surfaces.walls` | 1 / 1 / m | 0.05 / 1 / m | 0 / 1 / m | 0.05 / 1 / m |
//! | `surfaces.doors` | 1 / 1 / m | 0 / 1 / m | 0 / 1 / m | 0 / 1 / m |
//! | `surfaces.boxes` | 1 / 1 / m | 0.15 / 1 / m | 0 / 1 / m | 0.15 / 1 / m |
//! | `surfaces.bars` | 1 / 1 / m | 0.15 / 1 / m | 0.15 / 1 / m | 0.15 / 1 / m |
//! | `surfaces.drops` | 1 / 1 / m | 0.45 / 1.5 / m | 0.45 / 1.5 / m | 0.45 / 1.5 / m |
//! | `surfaces.movers` | 1 / 1 / m | 0.3 / 1 / m | 0.3 / 1 / m | 0.3 / 1 / m |
//! | `surfaces.ceiling` (and the sky) | 1 / 1 / m | 0.05 / 1 / m | 0.05 / 1 / m | 0.05 / 1 / m |
//! | `light.ambient` | 0.5 | 0.35 | 0.35 | 0.12 |
//! | `light.directional` | 0.5 | 0.65 | 0.65 | 0.22 |
//! | `light.direction` | [`DEFAULT_LIGHT_DIR`] | same | same | same |
//! | `camera.exposure_gain` | 1 | 1 | 1 | 2.8 |
//! | `camera.read_noise_dn` | 0 | 1.5 | 1.5 | 1.5 |
//! | `camera.shot_noise` | 0 | 0.03 | 0.03 | 0.03 |
//! | `camera.gain_variation` | 0 | 0.08 | 0.08 | 0.2 |
//! | `camera.gain_period_s` | 5 | 5 | 5 | 5 |
//! | `camera.right_gain_ratio` | 1 | 1 | 1 | 1 |
//! | `camera.vignetting` | 0 | 0.25 | 0.25 | 0.25 |
//! | `camera.exposure_s` | 0 | 0.008 | 0.008 | 0.008 |
//!
//! No surface is satin or glossy in any preset: a scenario asks for a shiny floor or
//! cupboard by `material` (in `[look.surfaces]` or on the item).
//!
//! # The models
//!
//! Shading of a surface point with normal `n`, albedo `a` (the texture, `contrast` scaling
//! its noise around the tint), seen along the view ray `d` from the camera:
//!
//! ```text
//! value = a * (ambient + directional * max(0, n . L) + sun) * 255 + specular + mirror
//! ```
//!
//! - `sun`: for each window with `sun_strength > 0`, `sun_strength * max(0, n . S)` where
//!   the ray from the point towards the sun `S` passes through the window's rectangle (floor
//!   and box faces; no occlusion test: a box between the window and the floor does not cast
//!   a shadow).
//! - `specular` (satin and glossy): Blinn-Phong from the directional light,
//!   `k * directional * max(0, n . h)^p * 255` with `h` the half vector of `L` and the
//!   direction to the camera, so it moves between the left and the right view; satin
//!   `k = `[`SATIN_SPECULAR`]`, p = `[`SATIN_SHININESS`] (weak and broad), glossy
//!   `k = `[`GLOSSY_SPECULAR`]`, p = `[`GLOSSY_SHININESS`] (stronger and sharper).
//! - `mirror` (glossy only): the view ray reflected at the point, `d - 2 (d . n) n`, is
//!   traced against the windows only (not occluded by anything); where it hits one,
//!   `R * brightness * 255` is added, with the Fresnel reflectance `R` of Schlick's model,
//!   `R0 + (1 - R0) (1 - |cos|)^5`, `R0 = `[`GLOSSY_R0`] (a sealed or varnished floor:
//!   weak looking down, strong at grazing angles).
//!
//! A window is drawn as its own surface: `brightness` times its albedo over the texture
//! mean, independent of the light (2.5 saturates the camera, which is what a window does).
//! The sky (where there is no ceiling) has the ceiling's surface look and is lit by
//! `ambient + directional` (0.9 of that times 255 before the camera).
//!
//! The camera, per image (left and right):
//!
//! - gain `g = exposure_gain * (1 + gain_variation * c(t))` on the left, times
//!   `right_gain_ratio` on the right, where `c` is a smooth curve in [-1, 1] of period
//!   `gain_period_s` with phases from the look's `seed` ([`CameraEffects::gain_at`]);
//! - vignetting: the light at a pixel is scaled by `1 - vignetting * (1 - cos^4 q) / (1 -
//!   cos^4 q_corner)`, `q` the angle of the pixel's ray off the optical axis, so the image
//!   corners lose exactly `vignetting` of their light;
//! - both are applied to the light before it is rounded to bytes (so a window saturates
//!   whatever the gain), then the motion blur (below), then the noise;
//! - noise: a pixel channel of `DN` (0..=255 after the gain) becomes
//!   `round(DN + sqrt(read_noise_dn^2 + shot_noise * g * DN) * z)`, clamped to 0..=255, with
//!   `z` a standard normal deviate (a sum of four uniform bytes of a counter-based hash of
//!   the seed, the frame time, the camera, the pixel and the channel: independent per pixel,
//!   channel, camera and frame, and the same every run). `shot_noise` is the shot-noise
//!   variance per DN of signal at gain 1 (photon noise, variance proportional to the light
//!   collected); the gain multiplies that noise with the signal, so the same output level
//!   reached with gain `g` has `g` times the shot variance: a dim scene brought up by
//!   `exposure_gain` is noisier than a bright one. A saturated channel (255) stays 255.
//!   `read_noise_dn` is output-referred (the same at every gain).
//! - motion blur: over `exposure_s` the chair moves at its forward speed and yaw rate; each
//!   pixel's image motion follows from the camera's velocity and the pixel's depth (the
//!   rigid-scene motion field), and the pixel is the mean of a few taps along that flow,
//!   centred on it (a gather blur).

use serde::Deserialize;

use crate::scenario::Problems;

/// The light direction of the `textured` look (towards the light, world frame), as the
/// renderer has always used it: unit to four decimals and used exactly as written, so the
/// textured look keeps its bytes. An explicit `light.direction` is normalised.
pub const DEFAULT_LIGHT_DIR: [f64; 3] = [-0.3152, 0.5254, 0.7901];
/// Blinn-Phong factor of a satin surface (share of the directional light).
pub const SATIN_SPECULAR: f64 = 0.06;
/// Blinn-Phong exponent of a satin surface (broad).
pub const SATIN_SHININESS: i32 = 8;
/// Blinn-Phong factor of a glossy surface.
pub const GLOSSY_SPECULAR: f64 = 0.3;
/// Blinn-Phong exponent of a glossy surface (sharp).
pub const GLOSSY_SHININESS: i32 = 64;
/// Reflectance of a glossy surface looked at square on (Schlick's `R0`).
pub const GLOSSY_R0: f64 = 0.05;
/// The most windows a world may hold.
pub const MAX_WINDOWS: usize = 16;

/// A surface's material.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Material {
    /// Lambert only (the default)
    #[default]
    Matte,
    /// a weak, broad highlight
    Satin,
    /// a stronger, sharper highlight and the mirror image of the windows
    Glossy,
}

impl Material {
    /// Every material, as written in scenario files.
    pub const NAMES: [&'static str; 3] = ["matte", "satin", "glossy"];

    /// The material of a scenario-file name.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "matte" => Some(Self::Matte),
            "satin" => Some(Self::Satin),
            "glossy" => Some(Self::Glossy),
            _ => None,
        }
    }

    /// The name used in scenario files.
    pub fn as_str(self) -> &'static str {
        Self::NAMES[self as usize]
    }
}

/// How one surface looks, resolved (preset, kind default and item override applied).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SurfaceLook {
    /// factor on the texture's noise, 0..=1: 1 the full texture, 0 a plain painted surface
    pub contrast: f64,
    /// factor on every octave's cell size (> 0): 2 makes the texture twice as coarse
    pub scale: f64,
    /// matte, satin or glossy
    pub material: Material,
    /// base colour (linear RGB, each in 0..=1) instead of the seed's pale tint
    pub tint: Option<[f64; 3]>,
}

impl Default for SurfaceLook {
    /// The full texture of today: contrast 1, scale 1, matte, the seed's tint.
    fn default() -> Self {
        Self {
            contrast: 1.0,
            scale: 1.0,
            material: Material::Matte,
            tint: None,
        }
    }
}

impl SurfaceLook {
    const fn with(contrast: f64, scale: f64) -> Self {
        Self {
            contrast,
            scale,
            material: Material::Matte,
            tint: None,
        }
    }

    /// A window's default: plain (contrast 0) and white.
    pub const WINDOW: Self = Self {
        contrast: 0.0,
        scale: 1.0,
        material: Material::Matte,
        tint: Some([1.0, 1.0, 1.0]),
    };
}

/// The default look of each kind of surface.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct SurfaceDefaults {
    /// the floor
    pub floor: SurfaceLook,
    /// `[[world.walls]]`
    pub walls: SurfaceLook,
    /// `[[world.boxes]]`
    pub boxes: SurfaceLook,
    /// `[[world.bars]]`
    pub bars: SurfaceLook,
    /// the jambs and lintels of `[[world.doors]]`
    pub doors: SurfaceLook,
    /// the step faces and lowered floor of `[[world.drops]]`
    pub drops: SurfaceLook,
    /// `[[world.movers]]`
    pub movers: SurfaceLook,
    /// the ceiling, or the sky where there is none
    pub ceiling: SurfaceLook,
}

/// The light, resolved.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Light {
    /// share of light every surface gets whatever its angle, 0..=1
    pub ambient: f64,
    /// strength of the directional light, 0..=2
    pub directional: f64,
    /// towards the light, world frame, unit
    pub direction: [f64; 3],
}

impl Default for Light {
    /// The renderer's fixed light of before: 0.5 ambient, 0.5 from [`DEFAULT_LIGHT_DIR`].
    fn default() -> Self {
        Self {
            ambient: 0.5,
            directional: 0.5,
            direction: DEFAULT_LIGHT_DIR,
        }
    }
}

/// What the camera does to the image, resolved (see the module doc for the models).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CameraEffects {
    /// scene-to-DN factor, 0.05..=10
    pub exposure_gain: f64,
    /// read noise, DN (standard deviation), >= 0
    pub read_noise_dn: f64,
    /// shot-noise variance per DN of signal at gain 1, >= 0
    pub shot_noise: f64,
    /// relative amplitude of the auto-exposure's drift of the gain, 0..=0.9
    pub gain_variation: f64,
    /// period of that drift, seconds, > 0
    pub gain_period_s: f64,
    /// the right camera's gain over the left one's, 0.5..=2
    pub right_gain_ratio: f64,
    /// share of light lost at the image corners, 0..=1
    pub vignetting: f64,
    /// exposure time for the motion blur, seconds, 0..=0.1
    pub exposure_s: f64,
}

impl Default for CameraEffects {
    /// The ideal camera: gain 1, no noise, no drift, no vignetting, no blur.
    fn default() -> Self {
        Self {
            exposure_gain: 1.0,
            read_noise_dn: 0.0,
            shot_noise: 0.0,
            gain_variation: 0.0,
            gain_period_s: 5.0,
            right_gain_ratio: 1.0,
            vignetting: 0.0,
            exposure_s: 0.0,
        }
    }
}

impl CameraEffects {
    /// The gain of camera `camera` (0 left, 1 right) at scenario time `t_s`, for a look
    /// seeded with `seed`: `exposure_gain * (1 + gain_variation * c(t))`, times
    /// `right_gain_ratio` on the right, with `c(t) = (sin(w t + p1) + 0.5 sin(2 w t + p2)) /
    /// 1.5` (in [-1, 1], period `gain_period_s`; the phases from the seed).
    pub fn gain_at(&self, seed: u64, t_s: f64, camera: usize) -> f64 {
        let mut g = self.exposure_gain;
        if self.gain_variation != 0.0 {
            let h = crate::texture::hash_u64(seed ^ 0xA17E_C0DE_0E1F_6A1E);
            let phase =
                |shift: u32| ((h >> shift) & 0xFFFF) as f64 / 65536.0 * std::f64::consts::TAU;
            let w = std::f64::consts::TAU / self.gain_period_s;
            let c = ((w * t_s + phase(0)).sin() + 0.5 * (2.0 * w * t_s + phase(16)).sin()) / 1.5;
            g *= 1.0 + self.gain_variation * c;
        }
        if camera == 1 {
            g *= self.right_gain_ratio;
        }
        g
    }

    /// Whether the images get noise.
    pub fn has_noise(&self) -> bool {
        self.read_noise_dn > 0.0 || self.shot_noise > 0.0
    }
}

/// A named look every field of which a scenario may override.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Preset {
    /// today's look: every surface fully textured, the fixed light, an ideal camera
    #[default]
    Textured,
    /// a typical painted room with a real camera
    Realistic,
    /// walls, doors and boxes plain paint, otherwise `realistic`
    Plain,
    /// `realistic` at a third of the light, brought up by the exposure gain
    Dim,
}

impl Preset {
    /// Every preset, as written in scenario files.
    pub const NAMES: [&'static str; 4] = ["textured", "realistic", "plain", "dim"];

    /// The preset of a scenario-file name.
    pub fn parse(name: &str) -> Option<Self> {
        match name {
            "textured" => Some(Self::Textured),
            "realistic" => Some(Self::Realistic),
            "plain" => Some(Self::Plain),
            "dim" => Some(Self::Dim),
            _ => None,
        }
    }

    /// The name used in scenario files.
    pub fn as_str(self) -> &'static str {
        Self::NAMES[self as usize]
    }

    /// The preset's look (the table in the module doc), seed 0.
    pub fn look(self) -> Look {
        let realistic = Look {
            preset: self,
            seed: 0,
            surfaces: SurfaceDefaults {
                floor: SurfaceLook::with(0.45, 1.5),
                walls: SurfaceLook::with(0.05, 1.0),
                boxes: SurfaceLook::with(0.15, 1.0),
                bars: SurfaceLook::with(0.15, 1.0),
                doors: SurfaceLook::with(0.0, 1.0),
                drops: SurfaceLook::with(0.45, 1.5),
                movers: SurfaceLook::with(0.3, 1.0),
                ceiling: SurfaceLook::with(0.05, 1.0),
            },
            light: Light {
                ambient: 0.35,
                directional: 0.65,
                direction: DEFAULT_LIGHT_DIR,
            },
            camera: CameraEffects {
                exposure_gain: 1.0,
                read_noise_dn: 1.5,
                shot_noise: 0.03,
                gain_variation: 0.08,
                gain_period_s: 5.0,
                right_gain_ratio: 1.0,
                vignetting: 0.25,
                exposure_s: 0.008,
            },
        };
        match self {
            Self::Textured => Look::default(),
            Self::Realistic => realistic,
            Self::Plain => {
                let mut l = realistic;
                l.surfaces.walls.contrast = 0.0;
                l.surfaces.doors.contrast = 0.0;
                l.surfaces.boxes.contrast = 0.0;
                l
            }
            Self::Dim => {
                let mut l = realistic;
                l.light.ambient = 0.12;
                l.light.directional = 0.22;
                l.camera.exposure_gain = 2.8;
                l.camera.gain_variation = 0.2;
                l
            }
        }
    }
}

/// A scenario's look, resolved: the preset with the explicit fields over it.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Look {
    /// the preset it started from
    pub preset: Preset,
    /// seed of the noise and of the auto-exposure's drift
    pub seed: u64,
    /// each kind's surface
    pub surfaces: SurfaceDefaults,
    /// the light
    pub light: Light,
    /// the camera
    pub camera: CameraEffects,
}

/// `[look]` as written: every field optional, over the preset.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LookSpec {
    /// `textured` (the default), `realistic`, `plain` or `dim`
    #[serde(default)]
    pub preset: Option<String>,
    /// seed of the camera noise and the gain drift (default 0)
    #[serde(default)]
    pub seed: u64,
    /// `[look.surfaces]`: per kind
    #[serde(default)]
    pub surfaces: SurfacesSpec,
    /// `[look.light]`
    #[serde(default)]
    pub light: LightSpec,
    /// `[look.camera]`
    #[serde(default)]
    pub camera: CameraSpec,
}

/// `[look.surfaces]`: one inline table per kind, each with any of the surface fields.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfacesSpec {
    /// the floor
    #[serde(default)]
    pub floor: Option<SurfaceSpec>,
    /// walls
    #[serde(default)]
    pub walls: Option<SurfaceSpec>,
    /// boxes
    #[serde(default)]
    pub boxes: Option<SurfaceSpec>,
    /// bars
    #[serde(default)]
    pub bars: Option<SurfaceSpec>,
    /// door frames
    #[serde(default)]
    pub doors: Option<SurfaceSpec>,
    /// drop-offs
    #[serde(default)]
    pub drops: Option<SurfaceSpec>,
    /// movers
    #[serde(default)]
    pub movers: Option<SurfaceSpec>,
    /// the ceiling (or the sky)
    #[serde(default)]
    pub ceiling: Option<SurfaceSpec>,
}

/// A surface's look as written (`surface = { ... }` on an item, or a kind in
/// `[look.surfaces]`): every field optional, over the default it refines.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SurfaceSpec {
    /// 0..=1
    #[serde(default)]
    pub contrast: Option<f64>,
    /// > 0
    #[serde(default)]
    pub scale: Option<f64>,
    /// `matte`, `satin` or `glossy` (checked by validation, so the error names the field)
    #[serde(default)]
    pub material: Option<String>,
    /// linear RGB, each in 0..=1
    #[serde(default)]
    pub tint: Option<[f64; 3]>,
}

impl SurfaceSpec {
    /// `base` with the fields given here over it (an unknown material keeps the base's;
    /// validation reports it).
    pub fn over(&self, base: SurfaceLook) -> SurfaceLook {
        SurfaceLook {
            contrast: self.contrast.unwrap_or(base.contrast),
            scale: self.scale.unwrap_or(base.scale),
            material: self
                .material
                .as_deref()
                .and_then(Material::parse)
                .unwrap_or(base.material),
            tint: self.tint.or(base.tint),
        }
    }

    /// Reports every bad value, each under `field` (`look.surfaces.walls`,
    /// `world.boxes[2].surface`).
    pub(crate) fn check(&self, p: &mut Problems, field: &str) {
        if let Some(c) = self.contrast {
            p.in_range(&format!("{field}.contrast"), c, 0.0, 1.0);
        }
        if let Some(s) = self.scale {
            if !(s.is_finite() && s > 0.0) {
                p.push(&format!("{field}.scale"), format_args!("{s} must be > 0"));
            }
        }
        if let Some(m) = &self.material {
            if Material::parse(m).is_none() {
                p.push(
                    &format!("{field}.material"),
                    format_args!("{m:?} is not one of {}", Material::NAMES.join(", ")),
                );
            }
        }
        if let Some(tint) = self.tint {
            for (i, c) in tint.iter().enumerate() {
                p.in_range(&format!("{field}.tint[{i}]"), *c, 0.0, 1.0);
            }
        }
    }
}

/// `[look.light]` as written.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LightSpec {
    /// 0..=1
    #[serde(default)]
    pub ambient: Option<f64>,
    /// 0..=2
    #[serde(default)]
    pub directional: Option<f64>,
    /// towards the light, world frame; normalised, must not be zero
    #[serde(default)]
    pub direction: Option<[f64; 3]>,
}

/// `[look.camera]` as written.
#[derive(Debug, Clone, PartialEq, Default, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CameraSpec {
    /// 0.05..=10
    #[serde(default)]
    pub exposure_gain: Option<f64>,
    /// >= 0, DN
    #[serde(default)]
    pub read_noise_dn: Option<f64>,
    /// >= 0
    #[serde(default)]
    pub shot_noise: Option<f64>,
    /// 0..=0.9
    #[serde(default)]
    pub gain_variation: Option<f64>,
    /// > 0, seconds
    #[serde(default)]
    pub gain_period_s: Option<f64>,
    /// 0.5..=2
    #[serde(default)]
    pub right_gain_ratio: Option<f64>,
    /// 0..=1
    #[serde(default)]
    pub vignetting: Option<f64>,
    /// 0..=0.1, seconds
    #[serde(default)]
    pub exposure_s: Option<f64>,
}

impl LookSpec {
    /// The preset (`textured` when none is given or the name is unknown; validation
    /// reports an unknown one).
    pub fn preset(&self) -> Preset {
        self.preset
            .as_deref()
            .and_then(Preset::parse)
            .unwrap_or_default()
    }

    /// The resolved look: the preset's values with every given field over them.
    /// Allocation-free.
    pub fn resolve(&self) -> Look {
        let mut look = self.preset().look();
        look.seed = self.seed;
        let s = &self.surfaces;
        let d = &mut look.surfaces;
        for (spec, target) in [
            (&s.floor, &mut d.floor),
            (&s.walls, &mut d.walls),
            (&s.boxes, &mut d.boxes),
            (&s.bars, &mut d.bars),
            (&s.doors, &mut d.doors),
            (&s.drops, &mut d.drops),
            (&s.movers, &mut d.movers),
            (&s.ceiling, &mut d.ceiling),
        ] {
            if let Some(spec) = spec {
                *target = spec.over(*target);
            }
        }
        let l = &self.light;
        look.light.ambient = l.ambient.unwrap_or(look.light.ambient);
        look.light.directional = l.directional.unwrap_or(look.light.directional);
        if let Some(dir) = l.direction {
            let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
            if n.is_finite() && n > 0.0 {
                look.light.direction = dir.map(|x| x / n);
            }
        }
        let c = &self.camera;
        let e = &mut look.camera;
        for (spec, target) in [
            (c.exposure_gain, &mut e.exposure_gain),
            (c.read_noise_dn, &mut e.read_noise_dn),
            (c.shot_noise, &mut e.shot_noise),
            (c.gain_variation, &mut e.gain_variation),
            (c.gain_period_s, &mut e.gain_period_s),
            (c.right_gain_ratio, &mut e.right_gain_ratio),
            (c.vignetting, &mut e.vignetting),
            (c.exposure_s, &mut e.exposure_s),
        ] {
            if let Some(v) = spec {
                *target = v;
            }
        }
        look
    }

    /// Reports every bad value of `[look]`, each naming its field.
    pub(crate) fn check(&self, p: &mut Problems) {
        if let Some(name) = &self.preset {
            if Preset::parse(name).is_none() {
                p.push(
                    "look.preset",
                    format_args!("{name:?} is not one of {}", Preset::NAMES.join(", ")),
                );
            }
        }
        let s = &self.surfaces;
        for (name, spec) in [
            ("floor", &s.floor),
            ("walls", &s.walls),
            ("boxes", &s.boxes),
            ("bars", &s.bars),
            ("doors", &s.doors),
            ("drops", &s.drops),
            ("movers", &s.movers),
            ("ceiling", &s.ceiling),
        ] {
            if let Some(spec) = spec {
                spec.check(p, &format!("look.surfaces.{name}"));
            }
        }
        let l = &self.light;
        if let Some(v) = l.ambient {
            p.in_range("look.light.ambient", v, 0.0, 1.0);
        }
        if let Some(v) = l.directional {
            p.in_range("look.light.directional", v, 0.0, 2.0);
        }
        if let Some(dir) = l.direction {
            let n = (dir[0] * dir[0] + dir[1] * dir[1] + dir[2] * dir[2]).sqrt();
            if !dir.iter().all(|x| x.is_finite()) {
                p.push(
                    "look.light.direction",
                    format_args!("{dir:?} must be finite"),
                );
            } else if n <= 1e-9 {
                p.push(
                    "look.light.direction",
                    format_args!("{dir:?} must not be zero"),
                );
            }
        }
        let c = &self.camera;
        let ranges = [
            ("exposure_gain", c.exposure_gain, 0.05, 10.0),
            ("gain_variation", c.gain_variation, 0.0, 0.9),
            ("right_gain_ratio", c.right_gain_ratio, 0.5, 2.0),
            ("vignetting", c.vignetting, 0.0, 1.0),
            ("exposure_s", c.exposure_s, 0.0, 0.1),
        ];
        for (name, value, lo, hi) in ranges {
            if let Some(v) = value {
                p.in_range(&format!("look.camera.{name}"), v, lo, hi);
            }
        }
        for (name, value) in [
            ("read_noise_dn", c.read_noise_dn),
            ("shot_noise", c.shot_noise),
        ] {
            if let Some(v) = value {
                p.at_least(&format!("look.camera.{name}"), v, 0.0);
            }
        }
        if let Some(v) = c.gain_period_s {
            if !(v.is_finite() && v > 0.0) {
                p.push("look.camera.gain_period_s", format_args!("{v} must be > 0"));
            }
        }
    }
}

#[cfg(test)]
mod tests {
    #![allow(clippy::unwrap_used, clippy::expect_used)]
    use super::*;

    #[test]
    fn no_look_is_the_textured_preset_and_the_old_constants() {
        let look = LookSpec::default().resolve();
        assert_eq!(look, Preset::Textured.look());
        assert_eq!(look.light.ambient, 0.5);
        assert_eq!(look.light.directional, 0.5);
        assert_eq!(look.light.direction, DEFAULT_LIGHT_DIR);
        assert_eq!(look.surfaces.walls, SurfaceLook::default());
        assert!(!look.camera.has_noise());
        assert_eq!(look.camera.gain_at(7, 3.0, 0), 1.0);
        assert_eq!(look.camera.gain_at(7, 3.0, 1), 1.0);
    }

    #[test]
    fn explicit_fields_override_the_preset() {
        let spec = LookSpec {
            preset: Some("dim".into()),
            surfaces: SurfacesSpec {
                walls: Some(SurfaceSpec {
                    contrast: Some(0.5),
                    material: Some("satin".into()),
                    ..SurfaceSpec::default()
                }),
                ..SurfacesSpec::default()
            },
            light: LightSpec {
                direction: Some([0.0, 0.0, 2.0]),
                ..LightSpec::default()
            },
            camera: CameraSpec {
                read_noise_dn: Some(4.0),
                ..CameraSpec::default()
            },
            ..LookSpec::default()
        };
        let look = spec.resolve();
        let dim = Preset::Dim.look();
        assert_eq!(look.preset, Preset::Dim);
        assert_eq!(look.surfaces.walls.contrast, 0.5);
        assert_eq!(look.surfaces.walls.material, Material::Satin);
        assert_eq!(look.surfaces.walls.scale, dim.surfaces.walls.scale);
        assert_eq!(look.surfaces.floor, dim.surfaces.floor);
        assert_eq!(look.light.direction, [0.0, 0.0, 1.0]);
        assert_eq!(look.light.ambient, dim.light.ambient);
        assert_eq!(look.camera.read_noise_dn, 4.0);
        assert_eq!(look.camera.exposure_gain, 2.8);
    }

    #[test]
    fn the_presets_keep_a_textured_floor_and_differ_as_documented() {
        for p in [Preset::Realistic, Preset::Plain, Preset::Dim] {
            let l = p.look();
            assert!(l.surfaces.floor.contrast >= 0.4, "{p:?}");
            assert_eq!(l.surfaces.doors.contrast, 0.0, "{p:?}");
            assert!(l.camera.has_noise(), "{p:?}");
            assert_eq!(Preset::parse(p.as_str()), Some(p));
        }
        let plain = Preset::Plain.look();
        assert_eq!(plain.surfaces.walls.contrast, 0.0);
        assert_eq!(plain.surfaces.boxes.contrast, 0.0);
        let (dim, real) = (Preset::Dim.look(), Preset::Realistic.look());
        let brightness =
            |l: &Look| (l.light.ambient + l.light.directional) * l.camera.exposure_gain;
        assert!((brightness(&dim) / brightness(&real) - 0.95).abs() < 0.1);
        assert!(dim.light.ambient < real.light.ambient / 2.5);
    }

    #[test]
    fn the_gain_drifts_smoothly_within_its_share() {
        let cam = CameraEffects {
            gain_variation: 0.2,
            gain_period_s: 4.0,
            right_gain_ratio: 1.1,
            exposure_gain: 2.0,
            ..CameraEffects::default()
        };
        let mut prev = cam.gain_at(3, 0.0, 0);
        let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
        for i in 1..4000 {
            let t = f64::from(i) * 0.001;
            let g = cam.gain_at(3, t, 0);
            assert!((g - prev).abs() < 0.002, "jump at {t}");
            assert!((cam.gain_at(3, t, 1) / g - 1.1).abs() < 1e-12);
            assert!((cam.gain_at(3, t + 4.0, 0) - g).abs() < 1e-9, "period");
            (lo, hi) = (lo.min(g), hi.max(g));
            prev = g;
        }
        assert!(
            lo >= 2.0 * 0.8 - 1e-9 && hi <= 2.0 * 1.2 + 1e-9,
            "{lo} {hi}"
        );
        assert!(hi - lo > 0.3, "{lo} {hi}");
        assert_ne!(cam.gain_at(3, 1.0, 0), cam.gain_at(4, 1.0, 0));
    }
}

//! Software rasterizer: draws a [`Scene`] as one picture of four orthographic views, with no
//! GPU and no display, so that the CLI and the service can make grasp thumbnails anywhere
//! (a headless server, a container, a test) and get the same bytes on every machine.
//!
//! # Layout
//!
//! The image is a 2 × 2 grid of square tiles of `tile` pixels: [`View::Front`] top-left,
//! [`View::Side`] top-right, [`View::Top`] bottom-left and [`View::Approach`] bottom-right,
//! separated by a [`GUTTER`]-pixel light grey ([`GUTTER_COLOR`]) cross, so the image is
//! `2 × tile + GUTTER` pixels square. The background is white ([`BACKGROUND`]).
//!
//! # Projection
//!
//! Orthographic, in the object frame (m, z up); see [`View`] for each camera. Every view
//! frames the bounding sphere of all the scene's vertices (centre: the midpoint of
//! [`Scene::bounds`], radius: half its diagonal) with a 5 % margin: whatever the viewing
//! direction nothing is clipped, and all four views share one scale (pixels per metre), so
//! sizes can be compared across them. [`project`] gives where a point lands.
//!
//! # Rasterization
//!
//! A z-buffer per tile; every triangle of every mesh, sampled at pixel centres. Contact
//! arrows are drawn last over everything else (their own depth only): an arrow runs from
//! inside the finger that pushes into the object, so depth would hide it where it matters. Vertices are
//! snapped to 1/256 pixel so that the edge functions are exact integers, and a top-left fill
//! rule gives a pixel centre lying exactly on an edge shared by two triangles to exactly one of
//! them: a closed or tiled mesh shows no cracks along its edges.
//!
//! # Shading
//!
//! Flat: the role's colour ([`MeshRole::color`](crate::render::MeshRole::color)) times
//! `0.35 + 0.65 |n · l|`, with `n` the triangle's face normal and `l` the viewing direction (a
//! headlight: faces turned toward the viewer are brightest, and no face is ever black). The
//! absolute value lights both sides alike, because the winding of the triangles is not
//! trusted. Degenerate triangles are skipped.
//!
//! # Determinism
//!
//! One thread, meshes and triangles in scene order, and a depth tie keeps the triangle drawn
//! first. The arithmetic is IEEE-754 additions, multiplications, divisions and square roots
//! only (no transcendental functions, whose last bit may differ between platforms' maths
//! libraries), so a scene gives the same pixels, and the same PNG bytes, on any machine.

use nalgebra::{Matrix3, Point3, Vector3};

use crate::error::{ErrorKind, HoldfastError, Result};
use crate::render::scene::{MeshRole, Scene};

/// Smallest accepted tile (pixels): below it the views are unreadable.
pub const MIN_TILE: u32 = 16;
/// Largest accepted tile (pixels): the image (8194² pixels) then takes about 200 MB.
pub const MAX_TILE: u32 = 4096;
/// Width (pixels) of the light grey cross separating the four tiles.
pub const GUTTER: u32 = 2;
/// Colour of the pixels no triangle covers (sRGB).
pub const BACKGROUND: [u8; 3] = [255, 255, 255];
/// Colour of the gutter between the tiles (sRGB).
pub const GUTTER_COLOR: [u8; 3] = [220, 220, 220];

/// The views frame the bounding sphere's radius times this.
const MARGIN: f64 = 1.05;
/// Brightness of a face seen edge-on.
const AMBIENT: f64 = 0.35;
/// Brightness added for a face seen head-on.
const DIFFUSE: f64 = 0.65;
/// cos 10°, written out rather than computed (see the module doc: no transcendentals).
const COS_10_DEG: f64 = 0.984_807_753_012_208;
/// Vertices are snapped to 1/2^8 pixel.
const SUBPIXEL_BITS: u32 = 8;
const ONE: i64 = 1 << SUBPIXEL_BITS;
const HALF: i64 = ONE / 2;
/// Largest |coordinate| (pixels) snapped to fixed point: 2^20 px is 2^28 sub-pixel units, so
/// an edge function (two products of differences) stays below 2^60. Vertices of a valid
/// scene lie inside the image, far below it.
const MAX_COORD_PX: f64 = (1u64 << 20) as f64;

/// One of the four views of the picture. The cameras are orthographic, in the object frame
/// (z up); "looks along" is the direction from the camera into the scene.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum View {
    /// Looks along +y (the camera is at −y), +z up, +x to the right. Top-left tile.
    Front,
    /// Looks along −x (the camera is at +x), +z up, +y to the right. Top-right tile.
    Side,
    /// Looks along −z (from above), +y up, +x to the right. Bottom-left tile.
    Top,
    /// Looks along [`Scene::approach`] (from the hand's root toward the object), with world
    /// +z made orthogonal to it as up, or +y when the approach is within 10° of ±z.
    /// Bottom-right tile.
    Approach,
}

impl View {
    /// The four views in drawing order.
    pub const ALL: [View; 4] = [View::Front, View::Side, View::Top, View::Approach];

    /// Lower-case name: `front`, `side`, `top` or `approach`.
    pub fn name(self) -> &'static str {
        match self {
            View::Front => "front",
            View::Side => "side",
            View::Top => "top",
            View::Approach => "approach",
        }
    }

    /// (column, row) of the view's tile in the 2 × 2 grid.
    fn cell(self) -> (u32, u32) {
        match self {
            View::Front => (0, 0),
            View::Side => (1, 0),
            View::Top => (0, 1),
            View::Approach => (1, 1),
        }
    }
}

/// An 8-bit sRGB image.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Image {
    /// Width (pixels).
    pub width: u32,
    /// Height (pixels).
    pub height: u32,
    /// Row-major pixels, top row first, 3 bytes (red, green, blue) per pixel.
    pub rgb: Vec<u8>,
}

impl Image {
    /// The colour of pixel (`x` right, `y` down, from the top-left corner); [`BACKGROUND`]
    /// outside the image (or if `rgb` is shorter than `width × height × 3`).
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        if x >= self.width || y >= self.height {
            return BACKGROUND;
        }
        let i = (y as usize)
            .checked_mul(self.width as usize)
            .and_then(|i| i.checked_add(x as usize))
            .and_then(|i| i.checked_mul(3));
        match i.and_then(|i| self.rgb.get(i..i.checked_add(3)?)) {
            Some(&[r, g, b]) => [r, g, b],
            _ => BACKGROUND,
        }
    }

    /// A white image for `tile`-pixel views, with the grey gutter painted.
    fn blank(tile: u32) -> Image {
        let side = 2 * tile + GUTTER;
        let n = side as usize;
        let mut rgb = vec![255u8; n * n * 3];
        let gutter = tile as usize..(tile + GUTTER) as usize;
        for (y, row) in rgb.chunks_exact_mut(n * 3).enumerate() {
            if gutter.contains(&y) {
                for px in row.chunks_exact_mut(3) {
                    px.copy_from_slice(&GUTTER_COLOR);
                }
            } else {
                for px in row[gutter.start * 3..gutter.end * 3].chunks_exact_mut(3) {
                    px.copy_from_slice(&GUTTER_COLOR);
                }
            }
        }
        Image {
            width: side,
            height: side,
            rgb,
        }
    }
}

/// Draws `scene` as the four views of `tile` × `tile` pixels each (see the module doc for the
/// layout), on a `2 × tile + GUTTER` pixels square image.
///
/// Errors: `tile` outside [`MIN_TILE`]..=[`MAX_TILE`] (`InvalidArgument`); a scene without
/// triangles (`EmptyInput`); a triangle referring to a missing vertex, a vertex that is not
/// finite in the object frame, or bounds too large to measure (`InvalidMesh`).
pub fn render(scene: &Scene, tile: u32) -> Result<Image> {
    if !(MIN_TILE..=MAX_TILE).contains(&tile) {
        return Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!("tile size {tile} pixels is out of range ({MIN_TILE} to {MAX_TILE})"),
        ));
    }
    validate(scene)?;
    let framing = Framing::of(scene);
    let mut image = Image::blank(tile);
    let tile_px = tile as usize;
    let mut depth = vec![f32::INFINITY; tile_px * tile_px];
    // Reused across meshes and views: no allocation per triangle or pixel.
    let mut projected = Vec::new();
    for view in View::ALL {
        depth.fill(f32::INFINITY);
        let camera = Camera::new(scene, &framing, tile, view);
        draw_view(scene, &camera, &mut image, &mut depth, &mut projected);
    }
    Ok(image)
}

/// Where `point` (object frame, m) lands in `view` of the image [`render`] draws with
/// `tile`-pixel views: continuous pixel coordinates in the whole image, x right and y down
/// from its top-left corner, so pixel `(x.floor(), y.floor())` is the one it falls in.
///
/// Costs one pass over the scene's vertices (it recomputes the framing). A scene whose
/// bounds are not finite, which [`render`] refuses, is framed as a 1 m sphere at the origin.
pub fn project(scene: &Scene, tile: u32, view: View, point: &Point3<f64>) -> (f64, f64) {
    Camera::new(scene, &Framing::of(scene), tile, view).to_pixel(point)
}

/// `image` as an 8-bit RGB PNG.
///
/// Errors: an empty image or one whose `rgb` is not `width × height × 3` bytes
/// (`InvalidArgument`).
pub fn encode_png(image: &Image) -> Result<Vec<u8>> {
    let expected = (image.width as usize)
        .checked_mul(image.height as usize)
        .and_then(|n| n.checked_mul(3));
    if image.width == 0 || image.height == 0 || expected != Some(image.rgb.len()) {
        return Err(HoldfastError::new(
            ErrorKind::InvalidArgument,
            format!(
                "cannot encode a {}×{} image from {} bytes of RGB",
                image.width,
                image.height,
                image.rgb.len()
            ),
        ));
    }
    let mut out = Vec::new();
    let mut encoder = png::Encoder::new(&mut out, image.width, image.height);
    encoder.set_color(png::ColorType::Rgb);
    encoder.set_depth(png::BitDepth::Eight);
    // Flat-shaded views on white compress well even at the fastest level, and large tiles
    // stay quick to encode.
    encoder.set_compression(png::Compression::Fast);
    let mut writer = encoder.write_header().map_err(png_error)?;
    writer.write_image_data(&image.rgb).map_err(png_error)?;
    writer.finish().map_err(png_error)?;
    Ok(out)
}

/// [`render`] then [`encode_png`]: the PNG of `scene` with `tile`-pixel views.
pub fn render_png(scene: &Scene, tile: u32) -> Result<Vec<u8>> {
    encode_png(&render(scene, tile)?)
}

fn png_error(err: png::EncodingError) -> HoldfastError {
    let kind = match err {
        png::EncodingError::IoError(_) => ErrorKind::Io,
        _ => ErrorKind::InvalidArgument,
    };
    HoldfastError::new(kind, format!("cannot encode the PNG: {err}"))
}

/// Refuses what cannot be drawn, so that the rasterizer only meets finite, indexed geometry.
fn validate(scene: &Scene) -> Result<()> {
    let mut triangles = 0usize;
    for mesh in &scene.meshes {
        let n = mesh.vertices.len();
        for (k, t) in mesh.triangles.iter().enumerate() {
            if let Some(&i) = t.iter().find(|&&i| i as usize >= n) {
                return Err(HoldfastError::new(
                    ErrorKind::InvalidMesh,
                    format!(
                        "mesh '{}': triangle {k} refers to vertex {i} but the mesh has {n}",
                        mesh.name
                    ),
                ));
            }
        }
        triangles += mesh.triangles.len();
        // In the object frame, so that a non-finite pose is caught too.
        if let Some(k) = mesh
            .world_vertices()
            .position(|v| !v.iter().all(|c| c.is_finite()))
        {
            return Err(HoldfastError::new(
                ErrorKind::InvalidMesh,
                format!("mesh '{}': vertex {k} is not finite", mesh.name),
            ));
        }
    }
    if triangles == 0 {
        return Err(HoldfastError::new(
            ErrorKind::EmptyInput,
            "the scene has no triangles to draw",
        ));
    }
    let (lo, hi) = scene.bounds();
    if !(hi - lo).norm().is_finite() {
        return Err(HoldfastError::new(
            ErrorKind::InvalidMesh,
            format!("the scene's bounds {lo} to {hi} are too large to draw"),
        ));
    }
    Ok(())
}

/// The sphere every view frames (object frame, m).
struct Framing {
    center: Point3<f64>,
    radius: f64,
}

impl Framing {
    fn of(scene: &Scene) -> Framing {
        let (lo, hi) = scene.bounds();
        let radius = (hi - lo).norm() / 2.0;
        if radius.is_finite() {
            Framing {
                center: nalgebra::center(&lo, &hi),
                radius,
            }
        } else {
            Framing {
                center: Point3::origin(),
                radius: 1.0,
            }
        }
    }
}

/// One view's orthographic camera: an orthonormal basis and the map to image pixels.
struct Camera {
    right: Vector3<f64>,
    up: Vector3<f64>,
    /// The viewing direction (into the scene); depth grows along it.
    forward: Vector3<f64>,
    center: Point3<f64>,
    /// Pixels per metre.
    scale: f64,
    /// The image pixel coordinates of the tile's centre.
    cx: f64,
    cy: f64,
    /// The tile's first column and row, and its size (pixels).
    x0: i64,
    y0: i64,
    tile: i64,
}

impl Camera {
    fn new(scene: &Scene, framing: &Framing, tile: u32, view: View) -> Camera {
        let (forward, up) = match view {
            View::Front => (Vector3::y(), Vector3::z()),
            View::Side => (-Vector3::x(), Vector3::z()),
            View::Top => (-Vector3::z(), Vector3::y()),
            View::Approach => approach_axes(&scene.approach),
        };
        let (col, row) = view.cell();
        // i64: `project` takes any tile, unchecked.
        let stride = tile as i64 + GUTTER as i64;
        let half = tile as f64 / 2.0;
        let scale = half / (MARGIN * framing.radius);
        // A scene shrunk to a point draws nothing visible: any finite scale will do.
        let scale = if scale.is_finite() {
            scale
        } else {
            half / MARGIN
        };
        Camera {
            right: forward.cross(&up),
            up,
            forward,
            center: framing.center,
            scale,
            cx: (col as i64 * stride) as f64 + half,
            cy: (row as i64 * stride) as f64 + half,
            x0: col as i64 * stride,
            y0: row as i64 * stride,
            tile: tile as i64,
        }
    }

    fn to_pixel(&self, point: &Point3<f64>) -> (f64, f64) {
        let d = point - self.center;
        (
            self.cx + d.dot(&self.right) * self.scale,
            self.cy - d.dot(&self.up) * self.scale,
        )
    }
}

/// The viewing direction and up of the approach view: along `approach` (−z when it is zero
/// or not finite, as [`Scene::of_grasp`] does), up the world +z made orthogonal to it, or +y
/// when the approach is within 10° of ±z (where +z is nearly parallel to it).
fn approach_axes(approach: &Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
    // Divide by the largest component first so that neither huge nor tiny vectors overflow.
    let largest = approach.amax();
    let finite = approach.iter().all(|c| c.is_finite());
    let forward = if finite && largest > 0.0 {
        (approach / largest).normalize()
    } else {
        -Vector3::z()
    };
    let reference = if forward.z.abs() > COS_10_DEG {
        Vector3::y()
    } else {
        Vector3::z()
    };
    let up = (reference - forward * forward.dot(&reference)).normalize();
    (forward, up)
}

/// A vertex in one view: fixed-point pixel coordinates and its depth.
#[derive(Clone, Copy)]
struct Projected {
    /// Image pixel coordinates in 1/2^SUBPIXEL_BITS pixel.
    x: i64,
    y: i64,
    /// Camera coordinates (m): along right, up and forward (the depth).
    camera: [f64; 3],
    /// Whether the coordinates could be snapped (finite, in range).
    valid: bool,
}

fn to_fixed(pixels: f64) -> Option<i64> {
    (pixels.abs() <= MAX_COORD_PX).then(|| (pixels * ONE as f64).round() as i64)
}

/// Draws every mesh of `scene` in `camera`'s tile; `depth` is the tile's cleared z-buffer.
fn draw_view(
    scene: &Scene,
    camera: &Camera,
    image: &mut Image,
    depth: &mut [f32],
    projected: &mut Vec<Projected>,
) {
    let view = Matrix3::from_rows(&[
        camera.right.transpose(),
        camera.up.transpose(),
        camera.forward.transpose(),
    ]);
    let mut target = Target {
        rgb: &mut image.rgb,
        width: image.width as usize,
        depth,
        x0: camera.x0,
        y0: camera.y0,
        tile: camera.tile,
    };
    // Contact arrows last and over everything else: an arrow starts inside the finger that
    // pushes and ends in the object, so with depth it would be hidden where it matters.
    let solids = scene.meshes.iter().filter(|m| m.role != MeshRole::Contact);
    let arrows = scene.meshes.iter().filter(|m| m.role == MeshRole::Contact);
    let mut arrows_begun = false;
    for (mesh, is_arrow) in solids.map(|m| (m, false)).chain(arrows.map(|m| (m, true))) {
        if is_arrow && !arrows_begun {
            target.depth.fill(f32::INFINITY);
            arrows_begun = true;
        }
        // Mesh frame straight to camera coordinates: one matrix product per vertex.
        let m = view * mesh.pose.rotation.to_rotation_matrix().matrix();
        let t = view * (mesh.pose.translation.vector - camera.center.coords);
        projected.clear();
        projected.extend(mesh.vertices.iter().map(|v| {
            let c = m * v.coords + t;
            let px = to_fixed(camera.cx + c.x * camera.scale);
            let py = to_fixed(camera.cy - c.y * camera.scale);
            match (px, py) {
                (Some(x), Some(y)) if c.z.is_finite() => Projected {
                    x,
                    y,
                    camera: [c.x, c.y, c.z],
                    valid: true,
                },
                _ => Projected {
                    x: 0,
                    y: 0,
                    camera: [0.0; 3],
                    valid: false,
                },
            }
        }));
        let color = mesh.role.color();
        for tri in &mesh.triangles {
            let (Some(a), Some(b), Some(c)) = (
                projected.get(tri[0] as usize),
                projected.get(tri[1] as usize),
                projected.get(tri[2] as usize),
            ) else {
                continue;
            };
            if a.valid && b.valid && c.valid {
                target.triangle(a, b, c, color);
            }
        }
    }
}

/// One tile of the image and its z-buffer.
struct Target<'a> {
    rgb: &'a mut [u8],
    /// Image width (pixels).
    width: usize,
    /// The tile's z-buffer (m along the view), row-major, `tile × tile`.
    depth: &'a mut [f32],
    x0: i64,
    y0: i64,
    tile: i64,
}

/// The edge function of the directed edge p → q: twice the signed area of (p, q, s) in
/// sub-pixel units², positive on the interior side of a positively oriented triangle.
struct Edge {
    px: i64,
    py: i64,
    dx: i64,
    dy: i64,
    /// 0 if the edge owns the pixel centres lying on it (top-left rule), else 1.
    min: i64,
}

impl Edge {
    fn new(p: &Projected, q: &Projected) -> Edge {
        let (dx, dy) = (q.x - p.x, q.y - p.y);
        // The inward normal (−dy, dx) in a fixed open half-plane of directions: of the two
        // triangles sharing an edge (traversing it in opposite directions), exactly one owns
        // it, and a point on a shared vertex goes to exactly one triangle of the fan.
        let owned = dy < 0 || (dy == 0 && dx > 0);
        Edge {
            px: p.x,
            py: p.y,
            dx,
            dy,
            min: if owned { 0 } else { 1 },
        }
    }

    fn at(&self, x: i64, y: i64) -> i64 {
        self.dx * (y - self.py) - self.dy * (x - self.px)
    }

    /// The change of [`Edge::at`] for one pixel right and one pixel down.
    fn steps(&self) -> (i64, i64) {
        (-self.dy * ONE, self.dx * ONE)
    }
}

impl Target<'_> {
    fn triangle(&mut self, a: &Projected, b: &Projected, c: &Projected, color: [u8; 3]) {
        let mut area = (b.x - a.x) * (c.y - a.y) - (b.y - a.y) * (c.x - a.x);
        if area == 0 {
            // Edge-on, or thinner than the snapping grid: covers no pixel centre.
            return;
        }
        // Either winding: orient positively, the edge functions then agree in sign inside.
        let (b, c) = if area < 0 {
            area = -area;
            (c, b)
        } else {
            (b, c)
        };
        // Pixels whose centres (p + ½) lie in the bounding box, clipped to the tile.
        let (x_lo, x_hi) = (a.x.min(b.x).min(c.x), a.x.max(b.x).max(c.x));
        let (y_lo, y_hi) = (a.y.min(b.y).min(c.y), a.y.max(b.y).max(c.y));
        let px_lo = (x_lo - HALF + ONE - 1).div_euclid(ONE).max(self.x0);
        let px_hi = (x_hi - HALF).div_euclid(ONE).min(self.x0 + self.tile - 1);
        let py_lo = (y_lo - HALF + ONE - 1).div_euclid(ONE).max(self.y0);
        let py_hi = (y_hi - HALF).div_euclid(ONE).min(self.y0 + self.tile - 1);
        if px_lo > px_hi || py_lo > py_hi {
            return;
        }
        // The face normal in camera coordinates: its third component is n · l.
        let [u, v] = [b, c].map(|p| [0, 1, 2].map(|k| p.camera[k] - a.camera[k]));
        let n = [
            u[1] * v[2] - u[2] * v[1],
            u[2] * v[0] - u[0] * v[2],
            u[0] * v[1] - u[1] * v[0],
        ];
        let length = (n[0] * n[0] + n[1] * n[1] + n[2] * n[2]).sqrt();
        if !(length > 0.0 && length.is_finite()) {
            return;
        }
        let light = AMBIENT + DIFFUSE * (n[2].abs() / length).min(1.0);
        let shade = color.map(|c| (c as f64 * light).round() as u8);

        // The edge opposite each vertex: its function, over the area, is that vertex's
        // barycentric weight.
        let edges = [Edge::new(b, c), Edge::new(c, a), Edge::new(a, b)];
        let z = [a.camera[2], b.camera[2], c.camera[2]];
        let inv_area = 1.0 / area as f64;
        let steps = edges.each_ref().map(Edge::steps);
        let min = edges.each_ref().map(|e| e.min);
        let (sx, sy) = (px_lo * ONE + HALF, py_lo * ONE + HALF);
        let mut row = edges.each_ref().map(|e| e.at(sx, sy));
        let columns = (px_hi - px_lo + 1) as usize;
        for py in py_lo..=py_hi {
            let mut e = row;
            let pixel = (py as usize) * self.width + px_lo as usize;
            let cell = ((py - self.y0) * self.tile + (px_lo - self.x0)) as usize;
            let (Some(rgb), Some(depth)) = (
                self.rgb.get_mut(pixel * 3..(pixel + columns) * 3),
                self.depth.get_mut(cell..cell + columns),
            ) else {
                return;
            };
            for (rgb, depth) in rgb.chunks_exact_mut(3).zip(depth.iter_mut()) {
                // All three at or above their minimum: one sign test on the OR.
                if ((e[0] - min[0]) | (e[1] - min[1]) | (e[2] - min[2])) >= 0 {
                    let d = ((e[0] as f64 * z[0] + e[1] as f64 * z[1] + e[2] as f64 * z[2])
                        * inv_area) as f32;
                    // Strictly nearer: a tie keeps the triangle drawn first.
                    if d < *depth {
                        *depth = d;
                        rgb.copy_from_slice(&shade);
                    }
                }
                for (e, step) in e.iter_mut().zip(&steps) {
                    *e += step.0;
                }
            }
            for (r, step) in row.iter_mut().zip(&steps) {
                *r += step.1;
            }
        }
    }
}

#[cfg(test)]
mod tests {

    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    use super::*;
    use crate::render::scene::{MeshRole, SceneMesh};

    const OBJECT: [u8; 3] = [235, 150, 50];
    const HAND: [u8; 3] = [70, 120, 200];

    /// A box of `half` extents centred on `center`, vertices in its own frame (so the pose
    /// is exercised), triangles facing outward.
    fn cuboid(name: &str, role: MeshRole, center: [f64; 3], half: [f64; 3]) -> SceneMesh {
        let vertices: Vec<Point3<f64>> = (0..8)
            .map(|i| {
                let s = |bit: u32, h: f64| if i & (1 << bit) == 0 { -h } else { h };
                Point3::new(s(0, half[0]), s(1, half[1]), s(2, half[2]))
            })
            .collect();
        let quads = [
            [0, 2, 6, 4],
            [1, 3, 7, 5],
            [0, 1, 5, 4],
            [2, 3, 7, 6],
            [0, 1, 3, 2],
            [4, 5, 7, 6],
        ];
        let mut triangles = Vec::new();
        for q in quads {
            for t in [[q[0], q[1], q[2]], [q[0], q[2], q[3]]] {
                // The box is centred on its frame's origin: outward is away from it.
                let [a, b, c] = t.map(|i: u32| vertices[i as usize].coords);
                let outward = (b - a).cross(&(c - a)).dot(&(a + b + c)) > 0.0;
                triangles.push(if outward { t } else { [t[0], t[2], t[1]] });
            }
        }
        SceneMesh {
            name: name.to_owned(),
            role,
            pose: Isometry3::translation(center[0], center[1], center[2]),
            vertices,
            triangles,
        }
    }

    fn scene(meshes: Vec<SceneMesh>, approach: Vector3<f64>) -> Scene {
        Scene {
            meshes,
            contacts: Vec::new(),
            approach,
            object_center: Point3::origin(),
            object_length: 0.1,
        }
    }

    /// A 10 cm object cube at the origin and a small hand box off along +x, raised so that
    /// it hides the object's centre in no view.
    fn object_and_hand() -> (Scene, Point3<f64>) {
        let hand = Point3::new(0.12, 0.0, 0.035);
        let s = scene(
            vec![
                cuboid("link", MeshRole::HandLink, hand.coords.into(), [0.015; 3]),
                cuboid("object", MeshRole::Object, [0.0; 3], [0.05; 3]),
            ],
            Vector3::new(0.0, 0.6, -0.8),
        );
        (s, hand)
    }

    fn pixel_at(image: &Image, scene: &Scene, tile: u32, view: View, p: &Point3<f64>) -> [u8; 3] {
        let (x, y) = project(scene, tile, view, p);
        assert!(
            x >= 0.0 && y >= 0.0,
            "{} {p} lands at {x}, {y}",
            view.name()
        );
        image.pixel(x.floor() as u32, y.floor() as u32)
    }

    /// `pixel` is `k × base` (to rounding) for one brightness k the shading can give: the
    /// channel ratios, so the hue, are the role's.
    fn is_shade_of(pixel: [u8; 3], base: [u8; 3]) -> bool {
        let sum = |c: [u8; 3]| c.iter().map(|&v| v as f64).sum::<f64>();
        let k = sum(pixel) / sum(base);
        (AMBIENT - 0.01..=1.01).contains(&k)
            && pixel
                .iter()
                .zip(base)
                .all(|(&p, b)| (p as f64 - k * b as f64).abs() <= 2.0)
    }

    /// The bytes of `view`'s tile, row by row.
    fn tile_bytes(image: &Image, tile: u32, view: View) -> Vec<u8> {
        let (col, row) = view.cell();
        let (x0, y0) = (col * (tile + GUTTER), row * (tile + GUTTER));
        (y0..y0 + tile)
            .flat_map(|y| (x0..x0 + tile).flat_map(move |x| image.pixel(x, y)))
            .collect()
    }

    #[test]
    fn object_and_hand_colours_land_where_project_puts_them() {
        let (s, hand) = object_and_hand();
        let tile = 96;
        let image = render(&s, tile).unwrap();
        assert_eq!(
            (image.width, image.height),
            (2 * tile + GUTTER, 2 * tile + GUTTER)
        );
        for view in View::ALL {
            let p = pixel_at(&image, &s, tile, view, &Point3::origin());
            assert!(
                is_shade_of(p, OBJECT),
                "{}: object centre shows {p:?}",
                view.name()
            );
            assert!(!is_shade_of(p, HAND), "{}: {p:?}", view.name());
        }
        for view in [View::Front, View::Top] {
            let p = pixel_at(&image, &s, tile, view, &hand);
            assert!(
                is_shade_of(p, HAND),
                "{}: hand centre shows {p:?}",
                view.name()
            );
            assert!(!is_shade_of(p, OBJECT), "{}: {p:?}", view.name());
        }
        // Axis-aligned faces seen head-on get the full colour.
        assert_eq!(
            pixel_at(&image, &s, tile, View::Front, &Point3::origin()),
            OBJECT
        );
        let w = image.width - 1;
        for (x, y) in [(0, 0), (w, 0), (0, w), (w, w)] {
            assert_eq!(image.pixel(x, y), BACKGROUND, "corner {x}, {y}");
        }
    }

    #[test]
    fn a_nearer_mesh_hides_a_farther_one_whatever_the_drawing_order() {
        let tile = 64;
        for hand_first in [true, false] {
            for side in [-1.0, 1.0] {
                // The hand box at −y is in front of the object for the Front camera (at −y);
                // at +y it is behind it.
                let hand = Point3::new(0.0, side * 0.1, 0.0);
                let mut meshes = vec![
                    cuboid("object", MeshRole::Object, [0.0; 3], [0.05; 3]),
                    cuboid("link", MeshRole::HandLink, hand.coords.into(), [0.02; 3]),
                ];
                if hand_first {
                    meshes.reverse();
                }
                let s = scene(meshes, Vector3::new(1.0, 0.0, 0.0));
                let image = render(&s, tile).unwrap();
                let front = pixel_at(&image, &s, tile, View::Front, &Point3::origin());
                let expected = if side < 0.0 { HAND } else { OBJECT };
                assert!(
                    is_shade_of(front, expected),
                    "hand at y = {}, drawn first: {hand_first}: front shows {front:?}",
                    hand.y
                );
                // From the side and from above they are apart: each shows at its centre.
                for view in [View::Side, View::Top] {
                    let o = pixel_at(&image, &s, tile, view, &Point3::origin());
                    let h = pixel_at(&image, &s, tile, view, &hand);
                    assert!(is_shade_of(o, OBJECT), "{}: {o:?}", view.name());
                    assert!(is_shade_of(h, HAND), "{}: {h:?}", view.name());
                }
                // The approach (along +x) sees the object's centre behind its near face.
                let a = pixel_at(&image, &s, tile, View::Approach, &Point3::origin());
                assert!(is_shade_of(a, OBJECT), "approach: {a:?}");
            }
        }
    }

    /// A quad in the y = 0 plane (facing the Front camera), as the two triangles a–b–c and
    /// a–c–d sharing the diagonal a–c.
    #[test]
    fn contact_arrows_show_through_what_hides_them() {
        // A contact marker inside the object cube: hidden by depth, drawn over it anyway;
        // a hand box inside the cube stays hidden.
        let (mut s, _) = object_and_hand();
        let inside = Point3::new(0.0, 0.0, 0.02);
        s.meshes.insert(
            0,
            cuboid(
                "contact_0",
                MeshRole::Contact,
                inside.coords.into(),
                [0.004; 3],
            ),
        );
        s.meshes.push(cuboid(
            "buried",
            MeshRole::HandLink,
            [0.0, 0.0, -0.02],
            [0.004; 3],
        ));
        let image = render(&s, 128).unwrap();
        for view in View::ALL {
            let p = pixel_at(&image, &s, 128, view, &inside);
            assert!(
                is_shade_of(p, MeshRole::Contact.color()),
                "{}: {p:?}",
                view.name()
            );
        }
        let p = pixel_at(&image, &s, 128, View::Front, &Point3::new(0.0, 0.0, -0.02));
        assert!(is_shade_of(p, OBJECT), "buried link: {p:?}");
    }

    fn quad(corners: [[f64; 2]; 4]) -> SceneMesh {
        SceneMesh {
            name: "quad".to_owned(),
            role: MeshRole::Object,
            pose: Isometry3::identity(),
            vertices: corners
                .iter()
                .map(|&[x, z]| Point3::new(x, 0.0, z))
                .collect(),
            triangles: vec![[0, 1, 2], [0, 2, 3]],
        }
    }

    #[test]
    fn two_triangles_sharing_a_diagonal_leave_no_crack() {
        // A square centred on the origin, on an odd tile: the origin lands on a pixel centre
        // and the 45° diagonal passes exactly through a pixel centre in every row, where a
        // strict coverage test on both triangles would leave a line of background.
        let tile = 101;
        let square = scene(
            vec![quad([[-1.0, -1.0], [1.0, -1.0], [1.0, 1.0], [-1.0, 1.0]])],
            Vector3::z(),
        );
        let image = render(&square, tile).unwrap();
        let (cx, cy) = project(&square, tile, View::Front, &Point3::origin());
        assert_eq!((cx, cy), (50.5, 50.5));
        let (ex, _) = project(&square, tile, View::Front, &Point3::new(1.0, 0.0, 1.0));
        let reach = (ex - cx).floor() as i64 - 2;
        assert!(reach > 20, "{reach}");
        for k in -reach..=reach {
            let (x, y) = ((50 + k) as u32, (50 - k) as u32);
            assert_ne!(image.pixel(x, y), BACKGROUND, "crack at {x}, {y}");
        }
        // An irregular quad: the diagonal crosses pixels at every offset.
        let tile = 128;
        let corners = [[-1.0, -0.8], [0.9, -1.0], [1.0, 0.9], [-0.85, 1.0]];
        let irregular = scene(vec![quad(corners)], Vector3::z());
        let image = render(&irregular, tile).unwrap();
        let (a, c) = (corners[0], corners[2]);
        for i in 1..1000 {
            let t = 0.02 + 0.96 * i as f64 / 1000.0;
            let p = Point3::new(a[0] + t * (c[0] - a[0]), 0.0, a[1] + t * (c[1] - a[1]));
            let px = pixel_at(&image, &irregular, tile, View::Front, &p);
            assert_ne!(px, BACKGROUND, "crack at {p}");
        }
    }

    #[test]
    fn a_jittered_grid_of_mixed_windings_has_no_holes() {
        // 40 × 40 cells on [−1, 1]² (y = 0), interior vertices moved by up to 0.3 cell,
        // alternating diagonals, every third triangle wound the other way.
        let n = 40usize;
        let cell = 2.0 / n as f64;
        let jitter = |i: usize, j: usize, salt: usize| {
            let h = (i.wrapping_mul(73_856_093) ^ j.wrapping_mul(19_349_663) ^ salt) % 1000;
            (h as f64 / 1000.0 - 0.5) * 0.6 * cell
        };
        let mut vertices = Vec::new();
        for j in 0..=n {
            for i in 0..=n {
                let inner = i > 0 && i < n && j > 0 && j < n;
                let (dx, dz) = if inner {
                    (jitter(i, j, 0), jitter(i, j, 83_492_791))
                } else {
                    (0.0, 0.0)
                };
                vertices.push(Point3::new(
                    -1.0 + i as f64 * cell + dx,
                    0.0,
                    -1.0 + j as f64 * cell + dz,
                ));
            }
        }
        let id = |i: usize, j: usize| (j * (n + 1) + i) as u32;
        let mut triangles = Vec::new();
        for j in 0..n {
            for i in 0..n {
                let [a, b, c, d] = [id(i, j), id(i + 1, j), id(i + 1, j + 1), id(i, j + 1)];
                let pair = if (i + j) % 2 == 0 {
                    [[a, b, c], [a, c, d]]
                } else {
                    [[a, b, d], [b, c, d]]
                };
                for t in pair {
                    let flip = triangles.len() % 3 == 0;
                    triangles.push(if flip { [t[0], t[2], t[1]] } else { t });
                }
            }
        }
        let s = scene(
            vec![SceneMesh {
                name: "grid".to_owned(),
                role: MeshRole::Object,
                pose: Isometry3::identity(),
                vertices,
                triangles,
            }],
            Vector3::y(),
        );
        for tile in [97, 160] {
            let image = render(&s, tile).unwrap();
            for view in [View::Front, View::Approach] {
                let (x_lo, y_lo) = project(&s, tile, view, &Point3::new(-0.98, 0.0, 0.98));
                let (x_hi, y_hi) = project(&s, tile, view, &Point3::new(0.98, 0.0, -0.98));
                let mut checked = 0;
                for y in y_lo.ceil() as u32..y_hi.floor() as u32 {
                    for x in x_lo.ceil() as u32..x_hi.floor() as u32 {
                        assert_ne!(image.pixel(x, y), BACKGROUND, "hole at {x}, {y}");
                        checked += 1;
                    }
                }
                assert!(checked > 3000, "{checked}");
            }
        }
    }

    #[test]
    fn shading_is_a_headlight_lighting_both_sides_alike() {
        // A quad facing the Front camera and one tilted 60° away (n · l = cos 60° = ½).
        let (sin, cos) = (3f64.sqrt() / 2.0, 0.5);
        let tilted = |x: f64, t: f64| Point3::new(x, -t * sin, 0.6 + t * cos);
        let meshes = vec![
            quad([[-0.5, -1.0], [0.5, -1.0], [0.5, 0.0], [-0.5, 0.0]]),
            SceneMesh {
                name: "tilted".to_owned(),
                role: MeshRole::HandLink,
                pose: Isometry3::identity(),
                vertices: vec![
                    tilted(-0.5, -0.4),
                    tilted(0.5, -0.4),
                    tilted(0.5, 0.4),
                    tilted(-0.5, 0.4),
                ],
                triangles: vec![[0, 1, 2], [0, 2, 3]],
            },
        ];
        let tile = 64;
        let s = scene(meshes.clone(), Vector3::y());
        let image = render(&s, tile).unwrap();
        let facing = pixel_at(&image, &s, tile, View::Front, &Point3::new(0.0, 0.0, -0.5));
        assert_eq!(facing, OBJECT);
        let lit = pixel_at(&image, &s, tile, View::Front, &tilted(0.0, 0.0));
        let expected = HAND.map(|c| (c as f64 * (AMBIENT + DIFFUSE * 0.5)).round() as u8);
        assert_eq!(lit, expected);
        // Reversing every triangle changes no pixel.
        let mut reversed = meshes;
        for mesh in &mut reversed {
            for t in &mut mesh.triangles {
                t.swap(1, 2);
            }
        }
        assert_eq!(render(&scene(reversed, Vector3::y()), tile).unwrap(), image);
    }

    #[test]
    fn the_approach_view_along_an_axis_is_that_fixed_view() {
        let (base, _) = object_and_hand();
        let tile = 48;
        let cases = [
            (Vector3::new(0.0, 2.0, 0.0), View::Front),
            (Vector3::new(-1.0, 0.0, 0.0), View::Side),
            (Vector3::new(0.0, 0.0, -1.0), View::Top),
            // Within 10° of −z: up falls back to +y, as in the top view.
            (Vector3::new(0.0, 1e-9, -1.0), View::Top),
            // Not a direction: the approach falls back to −z.
            (Vector3::new(f64::NAN, 0.0, 1.0), View::Top),
            (Vector3::zeros(), View::Top),
        ];
        for (approach, view) in cases {
            let s = Scene {
                approach,
                ..base.clone()
            };
            let image = render(&s, tile).unwrap();
            let (got, want) = (
                tile_bytes(&image, tile, View::Approach),
                tile_bytes(&image, tile, view),
            );
            let differing = got.iter().zip(&want).filter(|(a, b)| a != b).count();
            assert!(
                want.iter().any(|&b| b != 255) && differing == 0,
                "approach {approach:?} vs {}: {differing} bytes differ",
                view.name()
            );
        }
        // Looking straight up (+z) works too: up is +y, the object is seen from below.
        let s = Scene {
            approach: Vector3::new(0.0, 0.0, 3.0),
            ..base
        };
        let image = render(&s, tile).unwrap();
        let p = pixel_at(&image, &s, tile, View::Approach, &Point3::origin());
        assert!(is_shade_of(p, OBJECT), "{p:?}");
    }

    #[test]
    fn every_view_fits_the_whole_scene_at_one_scale() {
        // Small cubes at far corners of an elongated, off-centre scene.
        let centres = [[-0.3, 0.5, 0.1], [0.4, 0.8, 0.35], [0.05, 0.6, -0.2]];
        let meshes = centres
            .iter()
            .map(|&c| cuboid("cube", MeshRole::Object, c, [0.02; 3]))
            .collect();
        let s = scene(meshes, Vector3::new(1.0, -2.0, 0.5));
        let tile = 64;
        let image = render(&s, tile).unwrap();
        let (a, b) = (Point3::from(centres[0]), Point3::from(centres[1]));
        for view in View::ALL {
            let (col, row) = view.cell();
            let (x0, y0) = (col * (tile + GUTTER), row * (tile + GUTTER));
            for c in &centres {
                let (x, y) = project(&s, tile, view, &Point3::from(*c));
                let inside = (x0 as f64..(x0 + tile) as f64).contains(&x)
                    && (y0 as f64..(y0 + tile) as f64).contains(&y);
                assert!(inside, "{}: {c:?} at {x}, {y}", view.name());
            }
            // Nothing is clipped: the tile's border is background all round.
            for k in 0..tile {
                for (x, y) in [(k, 0), (k, tile - 1), (0, k), (tile - 1, k)] {
                    let p = image.pixel(x0 + x, y0 + y);
                    assert_eq!(p, BACKGROUND, "{}: border {x}, {y}", view.name());
                }
            }
            // One scale: a segment along the view's right axis keeps its length. Along x
            // in Front and Top, along y in Side.
            let (pa, pb) = (project(&s, tile, view, &a), project(&s, tile, view, &b));
            let (lo, hi) = s.bounds();
            let scale = tile as f64 / 2.0 / (MARGIN * (hi - lo).norm() / 2.0);
            let expected = match view {
                View::Front | View::Top => Some((b.x - a.x) * scale),
                View::Side => Some((b.y - a.y) * scale),
                View::Approach => None,
            };
            if let Some(expected) = expected {
                assert!((pb.0 - pa.0 - expected).abs() < 1e-9, "{}", view.name());
            }
        }
        // The gutter is grey.
        assert_eq!(image.pixel(tile, 3), GUTTER_COLOR);
        assert_eq!(image.pixel(3, tile + 1), GUTTER_COLOR);
    }

    #[test]
    fn rendering_is_deterministic_and_the_png_round_trips() {
        let (mut s, _) = object_and_hand();
        // A rotated pose, so the transform path is exercised.
        s.meshes[0].pose = Isometry3::from_parts(
            Translation3::new(0.12, 0.01, 0.03),
            UnitQuaternion::from_euler_angles(0.3, -0.2, 0.7),
        );
        let tile = 80;
        let first = render(&s, tile).unwrap();
        let second = render(&s, tile).unwrap();
        assert_eq!(first.rgb, second.rgb);
        let png_bytes = render_png(&s, tile).unwrap();
        assert_eq!(png_bytes, encode_png(&second).unwrap());
        let mut reader = png::Decoder::new(std::io::Cursor::new(&png_bytes))
            .read_info()
            .unwrap();
        let mut buf = vec![0; reader.output_buffer_size().unwrap()];
        let info = reader.next_frame(&mut buf).unwrap();
        assert_eq!((info.width, info.height), (first.width, first.height));
        assert_eq!(info.color_type, png::ColorType::Rgb);
        assert_eq!(info.bit_depth, png::BitDepth::Eight);
        assert_eq!(&buf[..info.buffer_size()], &first.rgb[..]);
        // An image whose bytes do not match its size is refused, and outside pixels are
        // background.
        let bad = Image {
            width: 3,
            height: 2,
            rgb: vec![0; 17],
        };
        assert_eq!(
            encode_png(&bad).unwrap_err().kind,
            ErrorKind::InvalidArgument
        );
        assert_eq!(bad.pixel(2, 1), BACKGROUND);
        assert_eq!(first.pixel(first.width, 0), BACKGROUND);
    }

    #[test]
    fn bad_tiles_and_empty_or_broken_scenes_are_errors() {
        let (s, _) = object_and_hand();
        for tile in [0, 8, 15, 4097, u32::MAX] {
            let err = render(&s, tile).unwrap_err();
            assert_eq!(err.kind, ErrorKind::InvalidArgument);
            assert!(err.message.contains(&tile.to_string()), "{}", err.message);
            assert!(render_png(&s, tile).is_err());
        }
        assert!(render(&s, MIN_TILE).is_ok());

        let empty = scene(Vec::new(), Vector3::z());
        assert_eq!(render(&empty, 64).unwrap_err().kind, ErrorKind::EmptyInput);
        // `project` on it does not panic either.
        let _ = project(&empty, 64, View::Approach, &Point3::origin());

        let mut no_triangles = cuboid("object", MeshRole::Object, [0.0; 3], [0.05; 3]);
        no_triangles.triangles.clear();
        let err = render(&scene(vec![no_triangles], Vector3::z()), 64).unwrap_err();
        assert_eq!(err.kind, ErrorKind::EmptyInput);

        let mut out_of_range = cuboid("object", MeshRole::Object, [0.0; 3], [0.05; 3]);
        out_of_range.triangles.push([0, 1, 8]);
        let err = render(&scene(vec![out_of_range], Vector3::z()), 64).unwrap_err();
        assert_eq!(err.kind, ErrorKind::InvalidMesh);
        assert!(err.message.contains("vertex 8"), "{}", err.message);

        for bad in [f64::NAN, f64::INFINITY] {
            let mut broken = cuboid("object", MeshRole::Object, [0.0; 3], [0.05; 3]);
            broken.vertices[3].y = bad;
            let err = render(&scene(vec![broken], Vector3::z()), 64).unwrap_err();
            assert_eq!(err.kind, ErrorKind::InvalidMesh, "{}", err.message);
        }
        let huge = cuboid("object", MeshRole::Object, [0.0; 3], [1e308; 3]);
        let err = render(&scene(vec![huge], Vector3::z()), 64).unwrap_err();
        assert_eq!(err.kind, ErrorKind::InvalidMesh);

        // Degenerate triangles (repeated vertices, a scene shrunk to a point) draw nothing.
        let mut point = cuboid("object", MeshRole::Object, [0.2; 3], [0.0; 3]);
        point.triangles.push([1, 1, 1]);
        let image = render(&scene(vec![point], Vector3::z()), 32).unwrap();
        let drawn = image
            .rgb
            .chunks_exact(3)
            .filter(|&p| p != BACKGROUND && p != GUTTER_COLOR)
            .count();
        assert_eq!(drawn, 0);
    }

    /// A latitude–longitude sphere: 2 × segments × rings triangles (those at the poles
    /// degenerate, which the renderer must skip).
    fn sphere(
        role: MeshRole,
        center: [f64; 3],
        radius: f64,
        segments: u32,
        rings: u32,
    ) -> SceneMesh {
        let mut vertices = Vec::new();
        for r in 0..=rings {
            let t = 2.0 * r as f64 / rings as f64 - 1.0;
            let ring_radius = (1.0 - t * t).max(0.0).sqrt();
            for s in 0..=segments {
                let a = std::f64::consts::TAU * s as f64 / segments as f64;
                vertices.push(Point3::new(
                    radius * ring_radius * a.cos(),
                    radius * ring_radius * a.sin(),
                    radius * t,
                ));
            }
        }
        let id = |r: u32, s: u32| r * (segments + 1) + s;
        let mut triangles = Vec::new();
        for r in 0..rings {
            for s in 0..segments {
                triangles.push([id(r, s), id(r, s + 1), id(r + 1, s + 1)]);
                triangles.push([id(r, s), id(r + 1, s + 1), id(r + 1, s)]);
            }
        }
        SceneMesh {
            name: "sphere".to_owned(),
            role,
            pose: Isometry3::translation(center[0], center[1], center[2]),
            vertices,
            triangles,
        }
    }

    #[test]
    fn a_ten_thousand_triangle_scene_shows_the_object_in_every_view() {
        let s = scene(
            vec![
                sphere(MeshRole::Object, [0.0; 3], 0.05, 80, 50),
                sphere(MeshRole::HandLink, [0.09, 0.0, 0.02], 0.02, 40, 25),
            ],
            // From the side away from the hand box: the object's centre is in sight.
            Vector3::new(0.2, 1.0, -0.4),
        );
        let triangles: usize = s.meshes.iter().map(|m| m.triangles.len()).sum();
        assert_eq!(triangles, 10_000);
        // Its speed is measured by `cargo bench --bench render`, not here.
        let image = render(&s, 256).unwrap();
        for view in View::ALL {
            let p = pixel_at(&image, &s, 256, view, &Point3::new(-0.01, 0.0, 0.0));
            assert!(is_shade_of(p, OBJECT), "{}: {p:?}", view.name());
        }
    }
}

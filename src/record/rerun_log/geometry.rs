//! URDF visual geometry as Rerun shapes, and poses as Rerun transforms.

use super::{log_error, path_part, RecordError};
use crate::engine::build::geometry_pose;
use crate::engine::EngineSetup;
use crate::model::{read_stl, Geometry, Shape};
use nalgebra::Isometry3;
use rerun::components::FillMode;
use rerun::{Color, RecordingStream};

/// Grey for visuals without a material colour.
const DEFAULT_RGBA: [f64; 4] = [0.7, 0.7, 0.72, 1.0];

fn colour(rgba: Option<[f64; 4]>) -> Color {
    let c = rgba
        .unwrap_or(DEFAULT_RGBA)
        .map(|x| (x.clamp(0.0, 1.0) * 255.0).round() as u8);
    Color::from_unmultiplied_rgba(c[0], c[1], c[2], c[3])
}

/// A pose as a Rerun transform (f32: the viewer's precision; the µm motion
/// itself is in the f64 time series).
pub(super) fn transform(pose: &Isometry3<f64>) -> rerun::Transform3D {
    let t = pose.translation.vector;
    let q = pose.rotation.coords;
    rerun::Transform3D::from_translation_rotation(
        [t.x as f32, t.y as f32, t.z as f32],
        rerun::Quaternion::from_xyzw([q.x as f32, q.y as f32, q.z as f32, q.w as f32]),
    )
}

/// Log the visuals of link `link` under `entity/<visual name>` (static: they
/// move with the link's transform at `entity`). Spheres of a driven tip are
/// drawn with its actuator's `radius_scale` (wear), groove flanks at the
/// scene's contact angle, as the engine built them.
pub(super) fn log_link_visuals(
    rec: &RecordingStream,
    setup: &EngineSetup,
    link: usize,
    radius_scale: f64,
    entity: &str,
) -> Result<(), RecordError> {
    let l = &setup.description.links[link];
    for (k, g) in l.visuals.iter().enumerate() {
        let name = g.name.clone().unwrap_or_else(|| format!("visual_{k}"));
        let path = format!("{entity}/{}", path_part(&name));
        let pose = geometry_pose(setup, &name, g);
        rec.log_static(path.as_str(), &transform(&pose))
            .map_err(log_error)?;
        log_shape(rec, &path, g, radius_scale)?;
    }
    Ok(())
}

fn log_shape(
    rec: &RecordingStream,
    path: &str,
    g: &Geometry,
    radius_scale: f64,
) -> Result<(), RecordError> {
    let c = colour(g.rgba);
    let result = match &g.shape {
        Shape::Cuboid(h) => rec.log_static(
            path,
            &rerun::Boxes3D::from_half_sizes([(h.x as f32, h.y as f32, h.z as f32)])
                .with_colors([c])
                .with_fill_mode(FillMode::Solid),
        ),
        Shape::Sphere(r) => rec.log_static(
            path,
            &rerun::Ellipsoids3D::from_radii([(r * radius_scale) as f32])
                .with_colors([c])
                .with_fill_mode(FillMode::Solid),
        ),
        // URDF cylinders are centred on their origin along z, like Rerun's.
        Shape::Cylinder(r, hl) => rec.log_static(
            path,
            &rerun::Cylinders3D::from_lengths_and_radii([2.0 * *hl as f32], [*r as f32])
                .with_colors([c])
                .with_fill_mode(FillMode::Solid),
        ),
        // Rerun capsules start at the origin; URDF ones are centred on it.
        Shape::Capsule(r, hl) => rec.log_static(
            path,
            &rerun::Capsules3D::from_lengths_and_radii([2.0 * *hl as f32], [*r as f32])
                .with_translations([(0.0, 0.0, -*hl as f32)])
                .with_colors([c])
                .with_fill_mode(FillMode::Solid),
        ),
        Shape::Mesh(file, scale) => {
            let mesh = read_stl(file, scale).map_err(RecordError::Log)?;
            let positions = mesh
                .vertices
                .iter()
                .map(|v| [v[0] as f32, v[1] as f32, v[2] as f32]);
            rec.log_static(
                path,
                &rerun::Mesh3D::new(positions)
                    .with_triangle_indices(mesh.triangles.iter().map(|t| (t[0], t[1], t[2])))
                    .with_albedo_factor(c.0),
            )
        }
    };
    result.map_err(log_error)
}

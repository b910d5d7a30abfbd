//! Triangle meshes of `<mesh>` geometry, read from STL with stl_io. Both the
//! engine (collision shapes) and the recorder (visuals) read them here.

use nalgebra::Vector3;
use std::path::Path;

/// A scaled triangle mesh in its geometry frame.
#[derive(Clone, Debug, PartialEq)]
pub struct TriangleMesh {
    /// Vertex positions, m (STL coordinates times the URDF scale).
    pub vertices: Vec<[f64; 3]>,
    /// Vertex indices of each triangle.
    pub triangles: Vec<[u32; 3]>,
}

/// Read the STL file at `path` and scale it per axis. The error names the
/// file and what is wrong with it.
pub fn read_stl(path: &Path, scale: &Vector3<f64>) -> Result<TriangleMesh, String> {
    let mut reader =
        std::fs::File::open(path).map_err(|e| format!("mesh {}: {e}", path.display()))?;
    let mesh = stl_io::read_stl(&mut reader)
        .map_err(|e| format!("mesh {}: not a readable STL file: {e}", path.display()))?;
    // stl_io stores f32 vertices; the scale is applied in f64.
    let vertices = mesh
        .vertices
        .iter()
        .map(|v| {
            [
                v.0[0] as f64 * scale.x,
                v.0[1] as f64 * scale.y,
                v.0[2] as f64 * scale.z,
            ]
        })
        .collect();
    let triangles = mesh
        .faces
        .iter()
        .map(|f| f.vertices.map(|i| i as u32))
        .collect();
    Ok(TriangleMesh {
        vertices,
        triangles,
    })
}

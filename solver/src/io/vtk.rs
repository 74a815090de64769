//! VTK UnstructuredGrid (.vtu, ASCII) snapshots of P1 fields on Γ_h for ParaView and
//! for `raftsweep-sim render` (raftsweep-viz's `vtu` module reads it back): points
//! are the cut points, cells the facets (triangles), point data the scalar fields
//! interpolated at the cut points and vector fields given per cut point.

use crate::cut::CutMesh;
use nalgebra::Vector3;
use std::fmt::Write as _;
use std::io::Write;

/// Writes the Γ_h triangulation with named nodal P1 scalar fields (interpolated at the
/// cut points) and named vector fields given per cut point (`cut.points.len()` each,
/// e.g. the surface velocity, which is not a nodal P1 field of the band mesh).
///
/// The first scalar and the first vector field are declared the active `Scalars` /
/// `Vectors` of the point data, so ParaView colours and glyphs them without setup.
pub fn write_surface(
    out: &mut impl Write,
    cut: &CutMesh,
    fields: &[(&str, &[f64])],
    vectors: &[(&str, &[Vector3<f64>])],
) -> std::io::Result<()> {
    let np = cut.points.len();
    let nc = cut.facets.len();
    // A wrong length would write a file that claims NumberOfPoints it does not hold.
    if let Some((name, v)) = vectors.iter().find(|(_, v)| v.len() != np) {
        return Err(std::io::Error::new(
            std::io::ErrorKind::InvalidInput,
            format!(
                "vector field '{name}' has {} values but Γ_h has {np} cut points",
                v.len()
            ),
        ));
    }
    let mut s = String::with_capacity(64 * np * (1 + vectors.len()));
    s.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">\n<UnstructuredGrid>\n");
    let _ = writeln!(s, "<Piece NumberOfPoints=\"{np}\" NumberOfCells=\"{nc}\">");
    s.push_str("<PointData");
    if let Some((name, _)) = fields.first() {
        let _ = write!(s, " Scalars=\"{name}\"");
    }
    if let Some((name, _)) = vectors.first() {
        let _ = write!(s, " Vectors=\"{name}\"");
    }
    s.push_str(">\n");
    for (name, u) in fields {
        let _ = writeln!(
            s,
            "<DataArray type=\"Float64\" Name=\"{name}\" format=\"ascii\">"
        );
        for p in &cut.points {
            let _ = writeln!(s, "{:?}", p.interpolate(u));
        }
        s.push_str("</DataArray>\n");
    }
    for (name, v) in vectors {
        let _ = writeln!(
            s,
            "<DataArray type=\"Float64\" Name=\"{name}\" NumberOfComponents=\"3\" format=\"ascii\">"
        );
        for x in v.iter() {
            let _ = writeln!(s, "{:?} {:?} {:?}", x.x, x.y, x.z);
        }
        s.push_str("</DataArray>\n");
    }
    s.push_str("</PointData>\n<Points>\n<DataArray type=\"Float64\" NumberOfComponents=\"3\" format=\"ascii\">\n");
    for p in &cut.points {
        let _ = writeln!(s, "{:?} {:?} {:?}", p.x.x, p.x.y, p.x.z);
    }
    s.push_str("</DataArray>\n</Points>\n<Cells>\n<DataArray type=\"Int64\" Name=\"connectivity\" format=\"ascii\">\n");
    for f in &cut.facets {
        let _ = writeln!(s, "{} {} {}", f.points[0], f.points[1], f.points[2]);
    }
    s.push_str("</DataArray>\n<DataArray type=\"Int64\" Name=\"offsets\" format=\"ascii\">\n");
    for k in 1..=nc {
        let _ = writeln!(s, "{}", 3 * k);
    }
    s.push_str("</DataArray>\n<DataArray type=\"UInt8\" Name=\"types\" format=\"ascii\">\n");
    for _ in 0..nc {
        s.push_str("5\n");
    }
    s.push_str("</DataArray>\n</Cells>\n</Piece>\n</UnstructuredGrid>\n</VTKFile>\n");
    out.write_all(s.as_bytes())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::discretization::SurfaceP1;
    use crate::levelset::Sphere;

    #[test]
    fn snapshot_lists_every_point_and_triangle_once() {
        let fe = SurfaceP1::new(2, Sphere::unit());
        let c: Vec<f64> = fe.mesh.vertices.iter().map(|x| x.z).collect();
        let mut buf = vec![];
        let u: Vec<Vector3<f64>> = fe
            .cut
            .points
            .iter()
            .map(|p| Vector3::z().cross(&p.x))
            .collect();
        write_surface(&mut buf, &fe.cut, &[("c", &c)], &[("u", &u)]).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let (np, nc) = (fe.cut.points.len(), fe.cut.facets.len());
        assert!(text.contains(&format!("NumberOfPoints=\"{np}\" NumberOfCells=\"{nc}\"")));
        // The lines between a named DataArray's opening tag and its closing tag.
        let section = |name: &str| {
            let start = text
                .split(&format!("Name=\"{name}\" "))
                .nth(1)
                .unwrap()
                .split_once(">\n")
                .unwrap()
                .1;
            start
                .split("</DataArray>")
                .next()
                .unwrap()
                .lines()
                .map(str::to_owned)
                .collect::<Vec<_>>()
        };
        assert_eq!(section("types").len(), nc);
        let conn = section("connectivity");
        assert_eq!(conn.len(), nc);
        assert!(
            conn.iter()
                .flat_map(|l| l.split(' '))
                .all(|i| i.parse::<usize>().unwrap() < np)
        );
        // c = z interpolated at the cut points stays within [-1, 1].
        let c_vals = section("c");
        assert_eq!(c_vals.len(), np);
        assert!(
            c_vals
                .iter()
                .all(|v| v.parse::<f64>().unwrap().abs() <= 1.0)
        );
        // u = e_z × x: three components per point, tangential (u · x = 0) and |u| ≤ 1.
        assert!(text.contains("<PointData Scalars=\"c\" Vectors=\"u\">"));
        assert!(text.contains("Name=\"u\" NumberOfComponents=\"3\""));
        let u_vals = section("u");
        assert_eq!(u_vals.len(), np);
        for (line, p) in u_vals.iter().zip(&fe.cut.points) {
            let v: Vec<f64> = line.split(' ').map(|x| x.parse().unwrap()).collect();
            assert_eq!(v.len(), 3);
            let v = Vector3::new(v[0], v[1], v[2]);
            assert!(v.dot(&p.x).abs() < 1e-12 && v.norm() <= 1.0 + 1e-12);
        }
    }

    #[test]
    fn a_vector_field_of_the_wrong_length_is_an_error_not_a_bad_file() {
        let fe = SurfaceP1::new(2, Sphere::unit());
        let u = vec![Vector3::zeros(); fe.cut.points.len() - 1];
        let mut buf = vec![];
        let err = write_surface(&mut buf, &fe.cut, &[], &[("u", &u)]).unwrap_err();
        assert_eq!(err.kind(), std::io::ErrorKind::InvalidInput);
        assert!(buf.is_empty());
    }
}

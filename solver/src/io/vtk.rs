//! VTK UnstructuredGrid (.vtu, ASCII) snapshots of P1 fields on Γ_h for ParaView:
//! points are the cut points, cells the facets (triangles), point data the fields
//! interpolated at the cut points.

use crate::cut::CutMesh;
use std::fmt::Write as _;
use std::io::Write;

/// Writes the Γ_h triangulation with named nodal P1 fields.
pub fn write_surface(
    out: &mut impl Write,
    cut: &CutMesh,
    fields: &[(&str, &[f64])],
) -> std::io::Result<()> {
    let np = cut.points.len();
    let nc = cut.facets.len();
    let mut s = String::with_capacity(64 * np);
    s.push_str("<?xml version=\"1.0\"?>\n<VTKFile type=\"UnstructuredGrid\" version=\"0.1\" byte_order=\"LittleEndian\">\n<UnstructuredGrid>\n");
    let _ = writeln!(s, "<Piece NumberOfPoints=\"{np}\" NumberOfCells=\"{nc}\">");
    s.push_str("<PointData>\n");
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
        write_surface(&mut buf, &fe.cut, &[("c", &c)]).unwrap();
        let text = String::from_utf8(buf).unwrap();
        let (np, nc) = (fe.cut.points.len(), fe.cut.facets.len());
        assert!(text.contains(&format!("NumberOfPoints=\"{np}\" NumberOfCells=\"{nc}\"")));
        let section = |name: &str| {
            let start = text
                .split(&format!("Name=\"{name}\" format=\"ascii\">\n"))
                .nth(1)
                .unwrap();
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
    }
}

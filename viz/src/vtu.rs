//! Reads a snapshot: a VTK UnstructuredGrid (.vtu) of triangles with named point
//! arrays, as the solver's `io::vtk::write_surface` writes it.
//!
//! The XML is parsed by `vtkio`, so ASCII and binary (base64) data, uncompressed or
//! zlib-compressed (as VTK's and ParaView's writers can write them) all load; this
//! module only checks that the grid is a triangle surface and sorts the point arrays
//! into scalars (1 component) and vectors (3 components). Rejected alternative: a
//! parser of the one ASCII layout the solver writes, which rejected any other file.
//! vtkio leaves out a point array whose values do not parse or do not match the
//! point count instead of failing, so such an array shows up as missing.

use crate::ToolError;
use nalgebra::Vector3;
use std::path::Path;
use vtkio::model::{Attribute, CellType, DataSet, UnstructuredGridPiece, VertexNumbers};

/// A triangulated surface with named point data, as read from a snapshot.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Snapshot {
    pub points: Vec<Vector3<f64>>,
    pub triangles: Vec<[u32; 3]>,
    pub scalars: Vec<(String, Vec<f64>)>,
    pub vectors: Vec<(String, Vec<Vector3<f64>>)>,
}

impl Snapshot {
    pub fn scalar(&self, name: &str) -> Option<&[f64]> {
        self.scalars
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }

    pub fn vector(&self, name: &str) -> Option<&[Vector3<f64>]> {
        self.vectors
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, v)| v.as_slice())
    }

    /// "c, mu (scalars); u (vectors)" for error messages.
    pub fn array_names(&self) -> String {
        let join = |names: Vec<&str>| {
            if names.is_empty() {
                "none".to_string()
            } else {
                names.join(", ")
            }
        };
        format!(
            "{} (scalars); {} (vectors)",
            join(self.scalars.iter().map(|(n, _)| n.as_str()).collect()),
            join(self.vectors.iter().map(|(n, _)| n.as_str()).collect())
        )
    }
}

/// Reads a snapshot file (whatever its extension); errors name the file.
pub fn read(path: &Path) -> Result<Snapshot, ToolError> {
    let file = std::fs::File::open(path)
        .map_err(|e| ToolError::Io(format!("reading {}: {e}", path.display())))?;
    let vtk = vtkio::Vtk::parse_xml(std::io::BufReader::new(file)).map_err(|e| {
        ToolError::Io(format!(
            "{}: not a readable VTK XML file: {e}",
            path.display()
        ))
    })?;
    from_data_set(vtk.data, Some(path))
        .map_err(|e| ToolError::Io(format!("{}: {e}", path.display())))
}

/// Parses a snapshot held in memory.
pub fn parse(text: &str) -> Result<Snapshot, String> {
    let vtk = vtkio::Vtk::parse_xml(text.as_bytes())
        .map_err(|e| format!("not a readable VTK XML file: {e}"))?;
    from_data_set(vtk.data, None)
}

/// The kind of a data set, for "expected UnstructuredGrid" messages.
fn kind(data: &DataSet) -> &'static str {
    match data {
        DataSet::ImageData { .. } => "ImageData",
        DataSet::StructuredGrid { .. } => "StructuredGrid",
        DataSet::RectilinearGrid { .. } => "RectilinearGrid",
        DataSet::UnstructuredGrid { .. } => "UnstructuredGrid",
        DataSet::PolyData { .. } => "PolyData",
        DataSet::Field { .. } => "Field",
    }
}

/// Checks the one piece of an UnstructuredGrid and converts it; `source` resolves the
/// pieces of a parallel (.pvtu) file.
fn from_data_set(data: DataSet, source: Option<&Path>) -> Result<Snapshot, String> {
    let DataSet::UnstructuredGrid { pieces, .. } = data else {
        return Err(format!(
            "holds {}, expected an UnstructuredGrid (.vtu)",
            kind(&data)
        ));
    };
    let mut pieces = pieces.into_iter();
    let piece = pieces.next().ok_or("has no <Piece>")?;
    if pieces.next().is_some() {
        return Err("has several Pieces; only one is supported".into());
    }
    let piece: UnstructuredGridPiece = piece
        .into_loaded_piece_data(source)
        .map_err(|e| e.to_string())?;
    let np = piece.num_points();
    let points = vectors3(&piece.points, "Points")?;
    if let Some(k) = points.iter().position(|p| !p.iter().all(|x| x.is_finite())) {
        return Err(format!("point {k} has a non-finite coordinate"));
    }
    let triangles = triangles(&piece, np)?;
    let mut snap = Snapshot {
        points,
        triangles,
        ..Default::default()
    };
    for attribute in piece.data.point {
        // Field data is a legacy-format construct that carries nothing the picture uses.
        let Attribute::DataArray(array) = attribute else {
            continue;
        };
        let label = format!("DataArray '{}'", array.name);
        if array.data.len() != array.num_comp() * np {
            return Err(format!(
                "{label} holds {} numbers, expected {} × NumberOfPoints = {}",
                array.data.len(),
                array.num_comp(),
                array.num_comp() * np
            ));
        }
        match array.num_comp() {
            1 => {
                let values = array
                    .data
                    .cast_into::<f64>()
                    .ok_or_else(|| format!("{label} is not numeric"))?;
                snap.scalars.push((array.name, values));
            }
            3 => {
                let values = vectors3(&array.data, &label)?;
                snap.vectors.push((array.name, values));
            }
            n => {
                return Err(format!(
                    "{label} has {n} components; only scalars (1) and vectors (3) are supported"
                ));
            }
        }
    }
    Ok(snap)
}

/// A flat x, y, z, x, y, z, … buffer as vectors.
fn vectors3(buffer: &vtkio::IOBuffer, what: &str) -> Result<Vec<Vector3<f64>>, String> {
    let flat = buffer
        .cast_into::<f64>()
        .ok_or_else(|| format!("{what} are not numeric"))?;
    if flat.len() % 3 != 0 {
        return Err(format!(
            "{what} hold {} numbers, not a multiple of 3",
            flat.len()
        ));
    }
    Ok(flat
        .chunks_exact(3)
        .map(|c| Vector3::new(c[0], c[1], c[2]))
        .collect())
}

/// The cells as triangles of point indices below `np`; anything else is an error.
fn triangles(piece: &UnstructuredGridPiece, np: usize) -> Result<Vec<[u32; 3]>, String> {
    let cells = &piece.cells;
    if let Some(k) = cells.types.iter().position(|&t| t != CellType::Triangle) {
        return Err(format!(
            "cell {k} has VTK type {}; only triangles (type 5) are supported",
            cells.types[k] as u8
        ));
    }
    let connectivity: Vec<u64> = match &cells.cell_verts {
        VertexNumbers::XML {
            connectivity,
            offsets,
        } => {
            // Offsets end each cell; some writers also lead with a 0.
            let ends = offsets.strip_prefix(&[0]).unwrap_or(offsets);
            if let Some(k) = (0..ends.len()).find(|&k| ends[k] != 3 * (k as u64 + 1)) {
                return Err(format!(
                    "cell {k} is not a triangle (offsets must be 3, 6, 9, …); only triangles are supported"
                ));
            }
            connectivity.clone()
        }
        VertexNumbers::Legacy { vertices, .. } => {
            if vertices.len() % 4 != 0 || vertices.chunks_exact(4).any(|c| c[0] != 3) {
                return Err("a cell is not a triangle; only triangles are supported".into());
            }
            vertices
                .chunks_exact(4)
                .flat_map(|c| c[1..].iter().map(|&i| u64::from(i)))
                .collect()
        }
    };
    let nc = cells.types.len();
    if connectivity.len() != 3 * nc {
        return Err(format!(
            "Cells 'connectivity' holds {} indices, expected 3 × NumberOfCells = {}",
            connectivity.len(),
            3 * nc
        ));
    }
    if let Some(i) = connectivity.iter().find(|&&i| i >= np as u64) {
        return Err(format!(
            "Cells 'connectivity' refers to point {i}, but there are only {np} points"
        ));
    }
    if nc == 0 {
        return Err("has no triangles".into());
    }
    Ok(connectivity
        .chunks_exact(3)
        .map(|t| [t[0] as u32, t[1] as u32, t[2] as u32])
        .collect())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use raftsweep_solver::discretization::SurfaceP1;
    use raftsweep_solver::io::vtk::write_surface;
    use raftsweep_solver::levelset::Sphere;

    /// A level-2 sphere with c = z and, optionally, the rigid rotation u = e_z × x, as
    /// the solver writes it.
    pub(crate) fn synthetic(with_u: bool) -> (SurfaceP1, String) {
        let fe = SurfaceP1::new(2, Sphere::unit());
        let c: Vec<f64> = fe.mesh.vertices.iter().map(|x| x.z).collect();
        let u: Vec<Vector3<f64>> = fe
            .cut
            .points
            .iter()
            .map(|p| Vector3::z().cross(&p.x))
            .collect();
        let vectors: &[(&str, &[Vector3<f64>])] = if with_u { &[("u", &u)] } else { &[] };
        let mut buf = vec![];
        write_surface(&mut buf, &fe.cut, &[("c", &c), ("mu", &c)], vectors).unwrap();
        (fe, String::from_utf8(buf).unwrap())
    }

    #[test]
    fn the_reader_reads_back_what_the_solver_wrote() {
        let (fe, text) = synthetic(true);
        let snap = parse(&text).unwrap();
        assert_eq!(snap.points.len(), fe.cut.points.len());
        for (p, q) in snap.points.iter().zip(&fe.cut.points) {
            assert_eq!(*p, q.x);
        }
        let tris: Vec<[u32; 3]> = fe.cut.facets.iter().map(|f| f.points).collect();
        assert_eq!(snap.triangles, tris);
        let c: Vec<f64> = fe.mesh.vertices.iter().map(|x| x.z).collect();
        let expect: Vec<f64> = fe.cut.points.iter().map(|p| p.interpolate(&c)).collect();
        assert_eq!(snap.scalar("c").unwrap(), expect.as_slice());
        assert_eq!(snap.scalars.len(), 2);
        let u = snap.vector("u").unwrap();
        for (v, p) in u.iter().zip(&fe.cut.points) {
            assert_eq!(*v, Vector3::z().cross(&p.x));
        }
        assert_eq!(snap.array_names(), "c, mu (scalars); u (vectors)");
    }

    #[test]
    fn a_compressed_binary_file_reads_the_same_as_the_ascii_one() {
        let (_, text) = synthetic(true);
        let ascii = parse(&text).unwrap();
        // Binary, zlib-compressed: a layout VTK's writers produce.
        let binary = vtkio::Vtk::parse_xml(text.as_bytes())
            .unwrap()
            .try_into_xml_format(vtkio::xml::Compressor::ZLib, 6)
            .unwrap()
            .to_string();
        assert!(binary.contains("vtkZLibDataCompressor"));
        assert!(!binary.contains("format=\"ascii\""));
        assert_eq!(parse(&binary).unwrap(), ascii);
    }

    #[test]
    fn broken_or_foreign_files_are_rejected_with_a_reason() {
        let (_, text) = synthetic(false);
        let cases = [
            (
                text.replace("UnstructuredGrid\" version", "PolyData\" version")
                    .replace("UnstructuredGrid>", "PolyData>"),
                "PolyData",
            ),
            (text.replace("Name=\"offsets\"", "Name=\"offs\""), "offsets"),
            (text.replacen("\n5\n", "\n9\n", 1), "type 9"),
            (
                text.replace("NumberOfCells=\"", "NumberOfCells=\"1"),
                "types",
            ),
            (text[..text.len() / 2].to_string(), "DataArray"),
            ("hello".to_string(), "not a readable VTK XML file"),
            (String::new(), "not a readable VTK XML file"),
        ];
        for (bad, needle) in cases {
            let err = parse(&bad).unwrap_err();
            assert!(err.contains(needle), "{err:?} should mention {needle:?}");
            assert!(!err.contains('\n'), "{err:?}");
        }
        // An index past the last point is caught here, not by the XML layer.
        let np = text.split("NumberOfPoints=\"").nth(1).unwrap();
        let np: usize = np[..np.find('"').unwrap()].parse().unwrap();
        let conn = "Name=\"connectivity\" format=\"ascii\">\n";
        let start = text.find(conn).unwrap() + conn.len();
        let end = start + text[start..].find(' ').unwrap();
        let bad = format!("{}{np}{}", &text[..start], &text[end..]);
        let err = parse(&bad).unwrap_err();
        assert!(err.contains("connectivity"), "{err}");
    }

    #[test]
    fn a_file_that_is_not_there_is_an_io_error_naming_it() {
        match read(Path::new("/nonexistent/c_t1s.vtu")) {
            Err(ToolError::Io(m)) => assert!(m.contains("c_t1s.vtu"), "{m}"),
            other => panic!("{other:?}"),
        }
    }
}

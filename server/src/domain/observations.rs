//! Measured data posted beside a sweep: the rows `t_s, metric, value[, cell_id, label]`
//! of a CSV file or a JSON array, checked whole before anything is stored.
//!
//! Every bad row is named with the place a user finds it: `line 7/t_s` in a CSV file
//! (the header is line 1), `/6/t_s` (a JSON pointer) in a JSON array. Rejected: serde's
//! derive for the JSON form, whose first error stops the parse and names no row.

use raftsweep_api::FieldError;
use raftsweep_api::types::NewObservation;

/// Most rows one request may carry (a microscopy series is tens to thousands).
pub const MAX_ROWS: usize = 100_000;
/// Longest label, in characters.
pub const MAX_LABEL_CHARS: usize = 200;
/// Errors listed before the rest are summed up in one line.
const MAX_ERRORS: usize = 50;

/// Columns of the CSV form, and keys of the JSON form.
pub const COLUMNS: [&str; 5] = ["t_s", "metric", "value", "cell_id", "label"];
const REQUIRED: [&str; 3] = ["t_s", "metric", "value"];

/// What a row may name: the sweep's metrics and cell ids.
pub struct Allowed<'a> {
    pub metrics: &'a [&'a str],
    pub cells: &'a [&'a str],
}

/// Collects the errors of a whole body, capped.
struct Errors {
    list: Vec<FieldError>,
    more: usize,
}

impl Errors {
    fn new() -> Self {
        Self {
            list: Vec::new(),
            more: 0,
        }
    }

    fn push(&mut self, field: String, reason: impl Into<String>) {
        if self.list.len() < MAX_ERRORS {
            self.list.push(FieldError::new(field, reason));
        } else {
            self.more += 1;
        }
    }

    fn finish<T>(mut self, ok: T) -> Result<T, Vec<FieldError>> {
        if self.list.is_empty() {
            return Ok(ok);
        }
        if self.more > 0 {
            self.list.push(FieldError::new(
                "/",
                format!("and {} more errors of the same kinds", self.more),
            ));
        }
        Err(self.list)
    }
}

/// Checks one row's values; `at` names the row (`line 7` or `/6`).
fn check_row(
    row: Fields,
    at: &str,
    allowed: &Allowed<'_>,
    errors: &mut Errors,
) -> Option<NewObservation> {
    let mut ok = true;
    let mut bad = |column: &str, reason: String| {
        errors.push(format!("{at}/{column}"), reason);
        ok = false;
    };
    let t_s = match row.t_s {
        Ok(t) if t.is_finite() && t >= 0.0 => t,
        Ok(t) => {
            bad("t_s", format!("must be a finite time ≥ 0 s, got {t}"));
            0.0
        }
        Err(e) => {
            bad("t_s", e);
            0.0
        }
    };
    let value = match row.value {
        Ok(v) if v.is_finite() => v,
        Ok(v) => {
            bad("value", format!("must be finite, got {v}"));
            0.0
        }
        Err(e) => {
            bad("value", e);
            0.0
        }
    };
    let metric = match row.metric {
        Ok(m) if allowed.metrics.contains(&m.as_str()) => m,
        Ok(m) => {
            bad(
                "metric",
                format!(
                    "unknown metric {m:?}; one of: {}",
                    allowed.metrics.join(", ")
                ),
            );
            m
        }
        Err(e) => {
            bad("metric", e);
            String::new()
        }
    };
    let cell_id = row.cell_id.filter(|c| !c.is_empty());
    if let Some(c) = &cell_id
        && !allowed.cells.contains(&c.as_str())
    {
        bad(
            "cell_id",
            format!(
                "no cell {c:?} in this sweep; its cells: {}",
                crate::text::list(allowed.cells)
            ),
        );
    }
    let label = row.label.filter(|l| !l.is_empty());
    if let Some(l) = &label
        && l.chars().count() > MAX_LABEL_CHARS
    {
        bad("label", format!("longer than {MAX_LABEL_CHARS} characters"));
    }
    ok.then_some(NewObservation {
        t_s,
        metric,
        value,
        cell_id,
        label,
    })
}

/// A row before its values are checked; each field its value or why it has none.
struct Fields {
    t_s: Result<f64, String>,
    metric: Result<String, String>,
    value: Result<f64, String>,
    cell_id: Option<String>,
    label: Option<String>,
}

fn too_many(n: usize) -> Vec<FieldError> {
    vec![FieldError::new(
        "/",
        format!("{n} rows; at most {MAX_ROWS} per request (post the rest in another)"),
    )]
}

/// Parses a CSV body with a header row naming some of [`COLUMNS`] (the three required).
pub fn parse_csv(body: &[u8], allowed: &Allowed<'_>) -> Result<Vec<Located>, Vec<FieldError>> {
    let mut reader = csv::ReaderBuilder::new()
        .trim(csv::Trim::All)
        .comment(Some(b'#'))
        .from_reader(body);
    let header = match reader.headers() {
        Ok(h) => h.clone(),
        Err(e) => return Err(vec![FieldError::new("line 1", format!("not CSV: {e}"))]),
    };
    let mut errors = Errors::new();
    let mut index = [None; 5];
    for (i, name) in header.iter().enumerate() {
        match COLUMNS.iter().position(|c| *c == name) {
            Some(k) if index[k].is_none() => index[k] = Some(i),
            Some(_) => errors.push(format!("line 1/{name}"), "column given twice"),
            None => errors.push(
                format!("line 1/{name}"),
                format!("unknown column; the columns are {}", COLUMNS.join(", ")),
            ),
        }
    }
    for (k, name) in COLUMNS.iter().enumerate().take(REQUIRED.len()) {
        if index[k].is_none() {
            errors.push(format!("line 1/{name}"), "required column missing");
        }
    }
    if !errors.list.is_empty() {
        return errors.finish(Vec::new());
    }
    let mut rows = Vec::new();
    let mut lines = Lines {
        body,
        byte: 0,
        line: 1,
    };
    for (n, record) in reader.records().enumerate() {
        if n >= MAX_ROWS {
            return Err(too_many(n + 1));
        }
        let record = match record {
            Ok(r) => r,
            Err(e) => {
                let line = e.position().map_or(n as u64 + 2, |p| lines.at(p.byte()));
                errors.push(format!("line {line}"), format!("not a CSV row: {e}"));
                continue;
            }
        };
        let line = record
            .position()
            .map_or(n as u64 + 2, |p| lines.at(p.byte()));
        let field = |k: usize| index[k].and_then(|i| record.get(i)).map(str::to_string);
        let number = |k: usize| -> Result<f64, String> {
            match field(k) {
                None => Err("missing".into()),
                Some(s) if s.is_empty() => Err("empty".into()),
                Some(s) => s.parse::<f64>().map_err(|_| format!("not a number: {s:?}")),
            }
        };
        let raw = Fields {
            t_s: number(0),
            metric: field(1)
                .filter(|m| !m.is_empty())
                .ok_or_else(|| "empty".to_string()),
            value: number(2),
            cell_id: field(3),
            label: field(4),
        };
        let at = format!("line {line}");
        if let Some(row) = check_row(raw, &at, allowed, &mut errors) {
            rows.push(Located { at, row });
        }
    }
    if rows.is_empty() && errors.list.is_empty() {
        errors.push("line 2".into(), "no rows after the header");
    }
    errors.finish(rows)
}

/// The line numbers of records, from their byte offsets met in increasing order. The
/// csv reader counts comment lines neither in its line numbers nor in where a record
/// starts (a record after a comment starts at the comment), which named the rows after
/// a comment one line too early; comment lines at the offset are skipped here.
struct Lines<'a> {
    body: &'a [u8],
    byte: usize,
    line: u64,
}

impl Lines<'_> {
    fn at(&mut self, byte: u64) -> u64 {
        let to = usize::try_from(byte).map_or(self.body.len(), |b| b.min(self.body.len()));
        if to > self.byte {
            self.line += self.body[self.byte..to]
                .iter()
                .filter(|&&b| b == b'\n')
                .count() as u64;
            self.byte = to;
        }
        let (mut line, mut at) = (self.line, to);
        while self.body.get(at) == Some(&b'#') {
            match self.body[at..].iter().position(|&b| b == b'\n') {
                Some(end) => {
                    at += end + 1;
                    line += 1;
                }
                None => break,
            }
        }
        line
    }
}

/// A parsed row and where it was (`line 7` of a CSV file, `/6` of a JSON array), to
/// name it in a later refusal.
#[derive(Clone, Debug, PartialEq)]
pub struct Located {
    pub at: String,
    pub row: NewObservation,
}

/// The rows of `rows` that repeat a stored observation exactly (same cell, label,
/// metric, time and value: the same file uploaded twice), named by where they are.
/// Uploading again without `replace` would count each measurement twice in the
/// fraction inside the envelope.
pub fn repeats_of_stored(rows: &[Located], stored: &[NewObservation]) -> Vec<FieldError> {
    fn key(o: &NewObservation) -> (Option<&str>, Option<&str>, &str, u64, u64) {
        (
            o.cell_id.as_deref(),
            o.label.as_deref(),
            o.metric.as_str(),
            o.t_s.to_bits(),
            o.value.to_bits(),
        )
    }
    let stored: std::collections::HashSet<_> = stored.iter().map(key).collect();
    rows.iter()
        .filter(|r| stored.contains(&key(&r.row)))
        .map(|r| {
            FieldError::new(
                r.at.clone(),
                "repeats an observation already stored (same cell, label, metric, t_s and \
                 value); upload with replace=true to replace the sweep's observations",
            )
        })
        .collect()
}

/// Parses a JSON array of objects with the keys of [`COLUMNS`].
pub fn parse_json(body: &[u8], allowed: &Allowed<'_>) -> Result<Vec<Located>, Vec<FieldError>> {
    use serde_json::Value;
    let doc: Value = serde_json::from_slice(body)
        .map_err(|e| vec![FieldError::new("/", format!("not valid JSON: {e}"))])?;
    let Value::Array(items) = doc else {
        return Err(vec![FieldError::new(
            "/",
            "expected an array of {\"t_s\", \"metric\", \"value\"[, \"cell_id\", \"label\"]} objects",
        )]);
    };
    if items.len() > MAX_ROWS {
        return Err(too_many(items.len()));
    }
    if items.is_empty() {
        return Err(vec![FieldError::new("/", "no rows")]);
    }
    let mut errors = Errors::new();
    let mut rows = Vec::with_capacity(items.len());
    for (i, item) in items.iter().enumerate() {
        let at = format!("/{i}");
        let Value::Object(map) = item else {
            errors.push(at, "expected an object");
            continue;
        };
        let mut known = true;
        for key in map.keys() {
            if !COLUMNS.contains(&key.as_str()) {
                errors.push(
                    format!("{at}/{key}"),
                    format!("unknown key; the keys are {}", COLUMNS.join(", ")),
                );
                known = false;
            }
        }
        let number = |k: &str| match map.get(k) {
            None => Err("missing".to_string()),
            Some(Value::Number(n)) => n.as_f64().ok_or_else(|| "not a number".to_string()),
            Some(other) => Err(format!("expected a number, got {other}")),
        };
        let text = |k: &str| match map.get(k) {
            None | Some(Value::Null) => Ok(None),
            Some(Value::String(s)) => Ok(Some(s.clone())),
            Some(other) => Err(format!("expected a string, got {other}")),
        };
        let mut optional = |k: &str, errors: &mut Errors| match text(k) {
            Ok(v) => v,
            Err(e) => {
                errors.push(format!("{at}/{k}"), e);
                known = false;
                None
            }
        };
        let cell_id = optional("cell_id", &mut errors);
        let label = optional("label", &mut errors);
        let raw = Fields {
            t_s: number("t_s"),
            metric: text("metric").and_then(|m| m.ok_or_else(|| "missing".to_string())),
            value: number("value"),
            cell_id,
            label,
        };
        if let Some(row) = check_row(raw, &at, allowed, &mut errors)
            && known
        {
            rows.push(Located { at, row });
        }
    }
    errors.finish(rows)
}

#[cfg(test)]
mod tests {
    use super::*;

    const METRICS: [&str; 2] = ["domain_count", "perimeter_R"];
    const CELLS: [&str; 1] = ["c0ffee0000000000"];

    fn allowed() -> Allowed<'static> {
        Allowed {
            metrics: &METRICS,
            cells: &CELLS,
        }
    }

    fn fields(e: &[FieldError]) -> Vec<&str> {
        e.iter().map(|f| f.field.as_str()).collect()
    }

    #[test]
    fn a_csv_file_with_optional_columns_in_any_order_parses() {
        let csv =
            "label,t_s,value,metric\nv1,0.5,12,domain_count\n# a comment\nv2, 1 ,7,domain_count\n";
        let rows = parse_csv(csv.as_bytes(), &allowed()).unwrap();
        assert_eq!(rows.len(), 2);
        assert_eq!(rows[1].at, "line 4", "the comment line counts");
        assert_eq!(
            rows[1].row,
            NewObservation {
                t_s: 1.0,
                metric: "domain_count".into(),
                value: 7.0,
                cell_id: None,
                label: Some("v2".into())
            }
        );
    }

    #[test]
    fn rows_that_repeat_stored_observations_are_named_where_they_are() {
        let csv = "t_s,metric,value,label\n0.5,domain_count,12,a\n# note\n1,domain_count,7,a\n\
                   1,domain_count,7,b\n";
        let rows = parse_csv(csv.as_bytes(), &allowed()).unwrap();
        let stored = vec![rows[1].row.clone(), rows[0].row.clone()];
        let repeats = repeats_of_stored(&rows, &stored);
        assert_eq!(fields(&repeats), ["line 2", "line 4"]);
        // Another label or value is another observation.
        assert!(repeats_of_stored(&rows[2..], &stored).is_empty());
    }

    #[test]
    fn bad_csv_rows_are_named_by_line_and_column() {
        let csv =
            "t_s,metric,value,cell_id\n0.5,domain_count,12,\n-1,domain_count,x,\n2,area,3,nope\n";
        let e = parse_csv(csv.as_bytes(), &allowed()).unwrap_err();
        assert_eq!(
            fields(&e),
            [
                "line 3/t_s",
                "line 3/value",
                "line 4/metric",
                "line 4/cell_id"
            ],
            "{e:?}"
        );
        assert!(e[2].reason.contains("domain_count, perimeter_R"), "{e:?}");
    }

    #[test]
    fn a_csv_header_without_a_required_column_or_with_an_unknown_one_is_refused() {
        let e = parse_csv(b"t_s,value,vesicle\n1,2,3\n", &allowed()).unwrap_err();
        assert_eq!(fields(&e), ["line 1/vesicle", "line 1/metric"], "{e:?}");
        let e = parse_csv(b"t_s,metric,value\n", &allowed()).unwrap_err();
        assert_eq!(fields(&e), ["line 2"]);
    }

    #[test]
    fn json_rows_are_named_by_pointer() {
        let body =
            br#"[{"t_s": 1, "metric": "domain_count", "value": 3, "cell_id": "c0ffee0000000000"},
                        {"t_s": "1", "metric": "domain_count", "value": 3},
                        {"t_s": 2, "metric": "domain_count", "value": 3, "vesicle": 1},
                        7]"#;
        let e = parse_json(body, &allowed()).unwrap_err();
        assert_eq!(fields(&e), ["/1/t_s", "/2/vesicle", "/3"], "{e:?}");
        let ok = parse_json(
            &body[..body.iter().position(|&b| b == b'}').unwrap() + 1]
                .iter()
                .chain(b"]")
                .copied()
                .collect::<Vec<u8>>(),
            &allowed(),
        )
        .unwrap();
        assert_eq!(ok[0].row.cell_id.as_deref(), Some("c0ffee0000000000"));
        assert_eq!(ok[0].at, "/0");
    }

    #[test]
    fn errors_are_capped_with_a_count_of_the_rest() {
        let mut csv = String::from("t_s,metric,value\n");
        for _ in 0..60 {
            csv.push_str("-1,domain_count,1\n");
        }
        let e = parse_csv(csv.as_bytes(), &allowed()).unwrap_err();
        assert_eq!(e.len(), MAX_ERRORS + 1);
        assert!(e[MAX_ERRORS].reason.starts_with("and 10 more"), "{e:?}");
    }
}

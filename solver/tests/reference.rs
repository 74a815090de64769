//! Convergence regression: the verification suite at max level 4 (what
//! `raftsweep-sim verify --max-level 4` prints) must reproduce the committed errors
//! (solver/tests/reference/verify-max-level-4.json) to 1 %, so a change that moves any
//! error of any verification case shows up even while its rate still passes.
//! Regenerate the file with `raftsweep-sim verify --max-level 4 --json FILE` after an
//! intended change, and say why in the commit.

use raftsweep_solver::verify::suite::{self, Case};
use serde_json::Value;

#[test]
fn verification_errors_match_the_committed_reference_to_one_percent() {
    let tables: Vec<_> = suite::run(Case::All, 4)
        .into_iter()
        .map(|t| t.table)
        .collect();
    let now = serde_json::to_value(&tables).unwrap();
    let reference: Value =
        serde_json::from_str(include_str!("reference/verify-max-level-4.json")).unwrap();
    let (now, reference) = (now.as_array().unwrap(), reference.as_array().unwrap());
    assert_eq!(
        now.len(),
        reference.len(),
        "the set of verification tables changed"
    );
    for (a, b) in now.iter().zip(reference) {
        assert_eq!(a["case"], b["case"]);
        let (ra, rb) = (a["rows"].as_array().unwrap(), b["rows"].as_array().unwrap());
        assert_eq!(ra.len(), rb.len(), "{}", a["case"]);
        for (x, y) in ra.iter().zip(rb) {
            assert_eq!(x["dofs"], y["dofs"], "{}", a["case"]);
            for (e, f) in x["errors"]
                .as_array()
                .unwrap()
                .iter()
                .zip(y["errors"].as_array().unwrap())
            {
                let (name, got, want) = (&e[0], e[1].as_f64().unwrap(), f[1].as_f64().unwrap());
                assert!(
                    (got - want).abs() <= 0.01 * want.abs(),
                    "{} level {} {name}: {got:e} vs reference {want:e}",
                    a["case"],
                    x["level"]
                );
            }
        }
    }
}

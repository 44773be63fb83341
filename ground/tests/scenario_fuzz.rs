//! A bounded run of the scenario fuzz harness (`rendezvous_ground::scenario::fuzzing`, which
//! `fuzz/` runs for hours): the shipped scenarios mutated as text and as JSON values
//! (absurd numbers, wrong types, fields dropped or duplicated, truncations, byte flips),
//! each refused with an error naming the file or parsed and planned without a panic.

use proptest::prelude::*;
use rendezvous_ground::scenario::fuzzing::{Verdict, scenario_bytes};
use serde_json::Value;
use std::path::PathBuf;

fn scenario_files() -> Vec<(String, String)> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../scenarios");
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap_or_else(|e| panic!("{}: {e}", dir.display()))
        .filter_map(|entry| entry.ok().map(|e| e.path()))
        .filter(|p| p.extension().is_some_and(|x| x == "json"))
        .map(|p| (p.display().to_string(), std::fs::read_to_string(&p).expect("readable scenario")))
        .collect();
    files.sort();
    assert!(files.len() >= 6, "the shipped scenarios: {files:?}");
    files
}

#[test]
fn every_shipped_scenario_passes_the_harness_as_valid() {
    for (path, text) in scenario_files() {
        match scenario_bytes(text.as_bytes()) {
            Verdict::Planned | Verdict::ValidNotPlanned => {}
            other => panic!("{path}: {other:?}"),
        }
    }
    assert_eq!(scenario_bytes(b"\xff\xfe"), Verdict::NotText);
}

#[test]
fn absurd_values_in_a_valid_scenario_are_refused_naming_the_field() {
    let (_, paper) =
        &scenario_files().into_iter().find(|(p, _)| p.ends_with("paper-two-uav.json")).expect("paper");
    let cases: [(&str, &str, &str); 11] = [
        ("\"v_pre_mps\": 0.5", "\"v_pre_mps\": 1e999", "time_allocation"),
        ("\"v_pre_mps\": 0.5", "\"v_pre_mps\": -0.5", "time_allocation.v_pre_mps"),
        ("\"v_pre_mps\": 0.5", "\"v_pre_mps\": 1e-320", "time_allocation.v_pre_mps"),
        ("\"order\": 7", "\"order\": 18446744073709551616", "planner.order"),
        ("\"order\": 7", "\"order\": 1000000", "planner.order"),
        ("[0, 1, 0], [1, 1, 1]", "[0, 1, 0], [1e308, 1, 1]", "vehicles[0].waypoints_m[1][0]"),
        ("\"v_pre_mps\": 0.5", "\"v_pre_mps\": 1e308", "time_allocation.v_pre_mps"),
        (
            "\"velocity_mps\": [0, 0, 0]",
            "\"velocity_mps\": [0, 1e308, 0]",
            "vehicles[0].start.velocity_mps[1]",
        ),
        ("[0, 1, 0], [1, 1, 1]", "[0, 1, 0], [0, 1, 0]", "vehicles[0].waypoints_m[1]"),
        ("\"id\": 1", "\"id\": 256", "vehicles[0].id"),
        ("\"id\": 2", "\"id\": 1", "vehicles[1].id"),
    ];
    for (from, to, path) in cases {
        assert!(paper.contains(from), "{from}");
        let text = paper.replacen(from, to, 1);
        match scenario_bytes(text.as_bytes()) {
            Verdict::Refused(message) => assert!(message.contains(path), "{to}: {message}"),
            // A subnormal speed is finite and positive, so it passes validation; the planner
            // refuses the times it gives, and says which vehicle.
            Verdict::PlanRefused(message) if to.contains("1e-320") => {
                assert!(message.starts_with("vehicles[0] (id 1)"), "{to}: {message}")
            }
            other => panic!("{to}: {other:?}"),
        }
    }
}

/// Once a panic ("capacity overflow"): a waypoint 1.8e19 m away made a mission so long that
/// the closest-approach search asked for more samples than memory holds; once a plan that
/// was not finite (a value of 1e308 overflowed the polynomial coefficients). Both are now
/// refused by validation, naming the field.
#[test]
fn a_waypoint_absurdly_far_away_gives_a_verdict_not_a_panic() {
    let (_, paper) =
        &scenario_files().into_iter().find(|(p, _)| p.ends_with("paper-two-uav.json")).expect("paper");
    let text = paper.replacen("[-1, 1, 0]", "[18446744073709551615, 1, 0]", 1);
    assert_ne!(&text, paper);
    match scenario_bytes(text.as_bytes()) {
        Verdict::Refused(message) => assert!(message.contains("is beyond the ±1e6 m"), "{message}"),
        other => panic!("{other:?}"),
    }
}

#[test]
fn deep_nesting_and_huge_inputs_are_refused_not_overflowed() {
    let deep = format!("{}{}", "[".repeat(100_000), "]".repeat(100_000));
    assert!(matches!(scenario_bytes(deep.as_bytes()), Verdict::Refused(_)));
    let wide = format!("{{\"name\": \"{}\"}}", "x".repeat(1 << 20));
    assert!(matches!(scenario_bytes(wide.as_bytes()), Verdict::Refused(_)));
}

/// Values that stress a parser and a planner: extremes, wrong types, empties.
fn absurd_value() -> impl Strategy<Value = Value> {
    prop_oneof![
        Just(Value::Null),
        Just(serde_json::json!(1e308)),
        Just(serde_json::json!(-1e308)),
        Just(serde_json::json!(5e-324)),
        Just(serde_json::json!(0)),
        Just(serde_json::json!(-1)),
        Just(serde_json::json!(u64::MAX)),
        Just(serde_json::json!(i64::MIN)),
        Just(serde_json::json!("")),
        Just(serde_json::json!("NaN")),
        Just(serde_json::json!([])),
        Just(serde_json::json!({})),
        Just(serde_json::json!([1e308, -1e308, 0])),
        Just(serde_json::json!(true)),
        (-1e4f64..1e4).prop_map(|x| serde_json::json!(x)),
    ]
}

/// Every place in `v` (paths of keys and indices), depth first.
fn places(v: &Value, here: &mut Vec<String>, out: &mut Vec<Vec<String>>) {
    out.push(here.clone());
    match v {
        Value::Object(map) => {
            for (k, child) in map {
                here.push(k.clone());
                places(child, here, out);
                here.pop();
            }
        }
        Value::Array(items) => {
            for (i, child) in items.iter().enumerate() {
                here.push(i.to_string());
                places(child, here, out);
                here.pop();
            }
        }
        _ => {}
    }
}

fn at_mut<'a>(v: &'a mut Value, path: &[String]) -> Option<&'a mut Value> {
    path.iter().try_fold(v, |v, key| match v {
        Value::Object(map) => map.get_mut(key),
        Value::Array(items) => key.parse::<usize>().ok().and_then(|i| items.get_mut(i)),
        _ => None,
    })
}

#[derive(Debug, Clone)]
enum JsonMutation {
    Replace(prop::sample::Index, Value),
    Remove(prop::sample::Index),
    Duplicate(prop::sample::Index),
    Insert(prop::sample::Index, String, Value),
}

fn json_mutation() -> impl Strategy<Value = JsonMutation> {
    prop_oneof![
        4 => (any::<prop::sample::Index>(), absurd_value()).prop_map(|(i, v)| JsonMutation::Replace(i, v)),
        2 => any::<prop::sample::Index>().prop_map(JsonMutation::Remove),
        2 => any::<prop::sample::Index>().prop_map(JsonMutation::Duplicate),
        1 => (any::<prop::sample::Index>(), "[a-z_]{1,12}", absurd_value())
            .prop_map(|(i, k, v)| JsonMutation::Insert(i, k, v)),
    ]
}

fn apply(doc: &mut Value, m: &JsonMutation) {
    let mut all = Vec::new();
    places(doc, &mut Vec::new(), &mut all);
    match m {
        JsonMutation::Replace(i, v) => {
            if let Some(slot) = at_mut(doc, &all[i.index(all.len())]) {
                *slot = v.clone();
            }
        }
        JsonMutation::Remove(i) | JsonMutation::Duplicate(i) => {
            let path = &all[i.index(all.len())];
            let Some((last, parent)) = path.split_last() else { return };
            let duplicate = matches!(m, JsonMutation::Duplicate(_));
            match at_mut(doc, parent) {
                Some(Value::Object(map)) if !duplicate => {
                    map.remove(last);
                }
                Some(Value::Array(items)) => {
                    if let Ok(k) = last.parse::<usize>()
                        && k < items.len()
                    {
                        if duplicate {
                            let copy = items[k].clone();
                            items.insert(k, copy);
                        } else {
                            items.remove(k);
                        }
                    }
                }
                _ => {}
            }
        }
        JsonMutation::Insert(i, key, v) => {
            if let Some(Value::Object(map)) = at_mut(doc, &all[i.index(all.len())]) {
                map.insert(key.clone(), v.clone());
            }
        }
    }
}

#[derive(Debug, Clone)]
enum TextMutation {
    Flip(prop::sample::Index, u8),
    Truncate(prop::sample::Index),
    Splice(prop::sample::Index, String),
}

fn text_mutation() -> impl Strategy<Value = TextMutation> {
    let fragment = prop_oneof![
        Just(",".to_owned()),
        Just("}".to_owned()),
        Just("\"".to_owned()),
        Just("1e999".to_owned()),
        Just("-0".to_owned()),
        Just("\\u0000".to_owned()),
        Just("\u{feff}".to_owned()),
        "[ -~]{0,8}",
    ];
    prop_oneof![
        (any::<prop::sample::Index>(), 1u8..=255).prop_map(|(i, x)| TextMutation::Flip(i, x)),
        any::<prop::sample::Index>().prop_map(TextMutation::Truncate),
        (any::<prop::sample::Index>(), fragment).prop_map(|(i, s)| TextMutation::Splice(i, s)),
    ]
}

fn apply_text(bytes: &mut Vec<u8>, m: &TextMutation) {
    if bytes.is_empty() {
        return;
    }
    match m {
        TextMutation::Flip(i, x) => {
            let at = i.index(bytes.len());
            bytes[at] ^= x;
        }
        TextMutation::Truncate(i) => bytes.truncate(i.index(bytes.len())),
        TextMutation::Splice(i, s) => {
            let at = i.index(bytes.len());
            bytes.splice(at..at, s.bytes());
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 48, max_shrink_iters: 100, ..ProptestConfig::default() })]

    #[test]
    fn json_mutations_of_shipped_scenarios_never_panic(
        file in any::<prop::sample::Index>(),
        mutations in proptest::collection::vec(json_mutation(), 1..4),
    ) {
        let files = scenario_files();
        let (_, text) = &files[file.index(files.len())];
        let mut doc: Value = serde_json::from_str(text).expect("shipped scenarios are JSON");
        for m in &mutations {
            apply(&mut doc, m);
        }
        scenario_bytes(doc.to_string().as_bytes());
    }

    #[test]
    fn text_mutations_of_shipped_scenarios_never_panic(
        file in any::<prop::sample::Index>(),
        mutations in proptest::collection::vec(text_mutation(), 1..6),
    ) {
        let files = scenario_files();
        let mut bytes = files[file.index(files.len())].1.clone().into_bytes();
        for m in &mutations {
            apply_text(&mut bytes, m);
        }
        scenario_bytes(&bytes);
    }
}

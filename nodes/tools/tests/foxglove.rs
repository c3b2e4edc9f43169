//! The shipped Foxglove layout (docs/foxglove/qvec-layout.json) refers only to what our bags
//! hold: every panel's topic is a channel of a recorded evaluation bag, every field on its
//! message path (filters included) is in that channel's ros2msg schema, with an array where the
//! path indexes one, and every index is inside the recorded arrays.

use qvec_msgs::{QValues, SimState};
use std::collections::BTreeMap;
use std::path::Path;

const ROOT: &str = concat!(env!("CARGO_MANIFEST_DIR"), "/../..");

/// The message definitions of a ros2msg schema: type name -> [(field type, field name)].
fn definitions(top: &str, schema: &str) -> BTreeMap<String, Vec<(String, String)>> {
    let mut defs = BTreeMap::new();
    let mut name = top.replace("/msg/", "/");
    let mut fields = Vec::new();
    for line in schema.lines() {
        if line.starts_with("====") {
            defs.insert(std::mem::take(&mut name), std::mem::take(&mut fields));
            continue;
        }
        if let Some(n) = line.strip_prefix("MSG: ") {
            name = n.trim().to_string();
            continue;
        }
        let l = line.split('#').next().unwrap().trim();
        let mut w = l.split_whitespace();
        if let (Some(t), Some(f)) = (w.next(), w.next()) {
            if !f.contains('=') && !l.contains('=') {
                fields.push((t.to_string(), f.to_string()));
            }
        }
    }
    defs.insert(name, fields);
    defs
}

/// Resolves `a.b[2].c` in the definitions from `top`; returns the indices used, by field.
fn resolve(defs: &BTreeMap<String, Vec<(String, String)>>, top: &str, path: &str) -> Result<Vec<(String, usize)>, String> {
    let mut ty = top.replace("/msg/", "/");
    let mut pkg = ty.split('/').next().unwrap().to_string();
    let mut indices = Vec::new();
    for part in path.split('.') {
        let (field, index) = match part.split_once('[') {
            Some((f, i)) => (f, Some(i.trim_end_matches(']').parse::<usize>().map_err(|e| format!("{part}: {e}"))?)),
            None => (part, None),
        };
        let def = defs.get(&ty).ok_or_else(|| format!("no definition of {ty} in the schema"))?;
        let (ft, _) = def.iter().find(|(_, n)| n == field).ok_or_else(|| format!("{ty} has no field {field:?}"))?;
        let is_array = ft.ends_with(']');
        if let Some(i) = index {
            if !is_array {
                return Err(format!("{ty}.{field} ({ft}) is not an array, but the path indexes it"));
            }
            indices.push((field.to_string(), i));
        }
        let base = ft.split('[').next().unwrap();
        ty = if base.contains('/') { base.to_string() } else { format!("{pkg}/{base}") };
        if let Some((p, _)) = base.split_once('/') {
            pkg = p.to_string();
        }
    }
    Ok(indices)
}

#[test]
fn the_foxglove_layout_refers_to_what_the_bags_hold() {
    let layout: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(format!("{ROOT}/docs/foxglove/qvec-layout.json")).unwrap()).unwrap();
    let bag = qvec_bag::Bag::open(Path::new(&format!("{ROOT}/bags/repro-case1-maximin-s0-e150-eval.mcap"))).unwrap();
    let state: SimState = bag.decode_all::<SimState>("sim_state").unwrap().remove(1).1;
    let q: QValues = bag.decode_all::<QValues>("q_values").unwrap().into_iter().map(|(_, m)| m).find(|m| m.kind == 0).unwrap();
    let lens: BTreeMap<&str, usize> = [
        ("rewards", state.rewards.len()),
        ("position", state.joint_state.position.len()),
        ("diagnostics", state.diagnostics.len()),
        ("values", q.values.len()),
    ]
    .into();
    let mut paths = Vec::new();
    for (id, cfg) in layout["configById"].as_object().unwrap() {
        for p in cfg["paths"].as_array().into_iter().flatten() {
            paths.push((id.clone(), p["value"].as_str().unwrap().to_string()));
        }
        if let Some(t) = cfg["topicPath"].as_str() {
            paths.push((id.clone(), t.to_string()));
        }
    }
    assert!(paths.len() >= 9, "{paths:?}");
    for (panel, p) in paths {
        let end = p.find(['{', '.']).unwrap_or(p.len());
        let topic = &p[..end];
        let ch = bag.channels.values().find(|c| c.topic == topic).unwrap_or_else(|| panic!("{panel}: {p}: no channel {topic} in the bag"));
        let defs = definitions(&ch.schema_name, &String::from_utf8_lossy(&ch.schema));
        let mut rest = &p[end..];
        while let Some(r) = rest.strip_prefix('{') {
            let (filter, after) = r.split_once('}').unwrap();
            let field = filter.split("==").next().unwrap();
            resolve(&defs, &ch.schema_name, field).unwrap_or_else(|e| panic!("{panel}: {p}: filter {filter}: {e}"));
            rest = after;
        }
        if let Some(fields) = rest.strip_prefix('.') {
            for (field, i) in resolve(&defs, &ch.schema_name, fields).unwrap_or_else(|e| panic!("{panel}: {p}: {e}")) {
                let n = lens.get(field.as_str()).unwrap_or_else(|| panic!("{panel}: {p}: no recorded length known for {field}"));
                assert!(i < *n, "{panel}: {p}: index {i} past the {n} recorded values of {field}");
            }
        }
    }
}

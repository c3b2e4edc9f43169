//! The reproduction's plan as data: its cells (a scene preset and a method), the section of the
//! results page each belongs to, and the behaviour expected of it. The paper's six cells come
//! from its Tables I-III and section IV-B; the Table III cells from docs/reward-design.md
//! section 5; the three-arm cells and the distribution operators' from the probed one-step
//! games (docs/three-arms.md, docs/strategies.md), written there before any of their training.
//! A cell without an expectation (the baselines, and the distribution operators on case 1,
//! where the probes disagree) is trained and classified like the others and has no pass mark.

use anyhow::{anyhow, Result};
use qvec_core::{Method, Operator};
use qvec_scene::behaviour::{ArmSet, Behaviour, Expectation};
use qvec_scene::{Preset, PresetScene};

/// A cell of the reproduction: a scene preset and a method, written `PRESET-METHOD`
/// ("case1-nash", "tri_asym-maximin"). [`Cell::from_str`](std::str::FromStr) accepts only the
/// cells of [`CELLS`] and lists them otherwise.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub struct Cell {
    pub preset: Preset,
    pub method: Method,
}

/// The part of the results page a cell is reported in, in the page's order.
#[derive(Clone, Copy, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub enum Section {
    /// The paper's six cells (Tables I-II, section IV-B).
    Paper,
    /// Case 2's costs on the "table3" scene, where the one-step game is the paper's Table III.
    TableIii,
    /// Not the paper's operators: the welfare maximum and independent DQN.
    Baselines,
    /// The distribution operators (correlated equilibria, mixed Nash).
    Strategies,
    /// Three arms around the pot.
    ThreeArms,
}

/// One row of the plan: a cell, its section, what is expected of it in words, and the
/// behaviours that pass (`None`: no pass mark).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct CellSpec {
    pub cell: Cell,
    pub section: Section,
    pub description: &'static str,
    pub expected: Option<&'static [Behaviour]>,
}

impl CellSpec {
    /// What a run of this cell is judged against.
    pub fn expectation<'a>(&'a self, name: &'a str) -> Expectation<'a> {
        Expectation { cell: name, description: self.description, accepts: self.expected }
    }
}

const fn cell(preset: Preset, op: Operator) -> Cell {
    Cell { preset, method: Method::QVector(op) }
}

const fn spec(cell: Cell, section: Section, description: &'static str, expected: &'static [Behaviour]) -> CellSpec {
    CellSpec { cell, section, description, expected: Some(expected) }
}

const fn open(cell: Cell, section: Section, description: &'static str) -> CellSpec {
    CellSpec { cell, section, description, expected: None }
}

/// Three arms lifting in these phases (bit i = arm i).
const fn tri(sets: &[ArmSet]) -> Behaviour {
    Behaviour::phases(3, sets)
}

const ALL3: Behaviour = Behaviour::All { arms: 3 };
const WELFARE: &str = "baseline: argmax of the summed Q-values (welfare maximum), no expectation";
const INDEPENDENT: &str = "baseline: independent DQN (own actions only, no Q exchange), no expectation";
const PROBES_DISAGREE: &str = "additional strategy, no expectation (the probes disagree: no arm / both)";

use Behaviour as B;
use Operator::{CeEgalitarian, CeUtilitarian, Max, Maximin, Nash, NashMixed, Welfare};
use Preset::{Case1, Case2, Table3, TriAsym, TriCase1, TriCase2};
use Section::{Baselines, Paper, Strategies, TableIii, ThreeArms};

/// Every cell of the reproduction, in the results page's order within each section.
pub const CELLS: &[CellSpec] = &[
    spec(cell(Case1, Max), Paper, "no arm", &[B::NoArm]),
    spec(cell(Case1, Nash), Paper, "one arm (either), or one then the other", &[B::LEFT, B::RIGHT, B::LEFT_THEN_RIGHT, B::RIGHT_THEN_LEFT]),
    spec(cell(Case1, Maximin), Paper, "both", &[B::BOTH]),
    spec(cell(Case2, Max), Paper, "left", &[B::LEFT]),
    spec(cell(Case2, Nash), Paper, "left, or left then right", &[B::LEFT, B::LEFT_THEN_RIGHT]),
    spec(cell(Case2, Maximin), Paper, "both", &[B::BOTH]),
    // Nash should lift the left arm and then the right in some seeds (the paper's Fig.
    // "Nash05_1"; bar 2 of 6), so only that passes; Max should still lift the left alone.
    spec(cell(Table3, Nash), TableIii, "left then right (Table III; bar 2 of 6 seeds)", &[B::LEFT_THEN_RIGHT]),
    spec(cell(Table3, Max), TableIii, "left", &[B::LEFT]),
    open(cell(Case1, Welfare), Baselines, WELFARE),
    open(cell(Case2, Welfare), Baselines, WELFARE),
    open(Cell { preset: Case1, method: Method::Independent }, Baselines, INDEPENDENT),
    open(Cell { preset: Case2, method: Method::Independent }, Baselines, INDEPENDENT),
    // On case 1 the stage game of constant policies gives no arm and the one-step rollout both
    // (as for Nash, whose learned behaviour is one arm: the one-step game does not decide case 1).
    open(cell(Case1, CeUtilitarian), Strategies, PROBES_DISAGREE),
    open(cell(Case1, CeEgalitarian), Strategies, PROBES_DISAGREE),
    open(cell(Case1, NashMixed), Strategies, PROBES_DISAGREE),
    // On case 2 both probes (`qvec probe --preset case2 --rollout ce_utilitarian --rollout
    // ce_egalitarian --rollout nash_mixed`) give the left arm alone for every one of them.
    spec(cell(Case2, CeUtilitarian), Strategies, "left (both probes)", &[B::LEFT]),
    spec(cell(Case2, CeEgalitarian), Strategies, "left (both probes)", &[B::LEFT]),
    spec(cell(Case2, NashMixed), Strategies, "left (both probes)", &[B::LEFT]),
    // The picks at the start state and along the lift of the probed games (docs/three-arms.md).
    spec(cell(TriCase1, Max), ThreeArms, "no arm (Max holds at every probed state)", &[B::NoArm]),
    spec(
        cell(TriCase1, Nash),
        ThreeArms,
        "one arm (any), or one then one other; never all three",
        &[tri(&[1]), tri(&[2]), tri(&[4]), tri(&[1, 2]), tri(&[1, 4]), tri(&[2, 1]), tri(&[2, 4]), tri(&[4, 1]), tri(&[4, 2])],
    ),
    spec(cell(TriCase1, Maximin), ThreeArms, "all three together, level", &[ALL3]),
    spec(cell(TriCase2, Max), ThreeArms, "arm 0 alone", &[tri(&[1])]),
    spec(cell(TriCase2, Nash), ThreeArms, "arm 0, or arm 0 then one other arm", &[tri(&[1]), tri(&[1, 2]), tri(&[1, 4])]),
    spec(cell(TriCase2, Maximin), ThreeArms, "all three together, level", &[ALL3]),
    spec(cell(TriAsym, Max), ThreeArms, "arms 0 and 1 together (arm 2 holding)", &[tri(&[0b011])]),
    spec(cell(TriAsym, Nash), ThreeArms, "arms 0 and 1 together (arm 2 holding)", &[tri(&[0b011])]),
    spec(cell(TriAsym, Maximin), ThreeArms, "all three together, level", &[ALL3]),
];

/// The cells of one section, in the page's order.
pub fn section(s: Section) -> impl Iterator<Item = &'static CellSpec> {
    CELLS.iter().filter(move |c| c.section == s)
}

/// The cells `qvec reproduce` runs when none are named: the paper's.
pub fn default_cells() -> Vec<Cell> {
    section(Paper).map(|c| c.cell).collect()
}

impl Cell {
    /// Its row of the plan (every `Cell` made by parsing has one).
    pub fn spec(&self) -> &'static CellSpec {
        CELLS.iter().find(|c| c.cell == *self).unwrap_or_else(|| panic!("cell {self} is not in the plan"))
    }

    /// The arms of its scene.
    pub fn arms(&self) -> usize {
        self.preset.arms()
    }

    /// The cost vector as the tables show it, "(0,-5,-5)", and the preset's name where its
    /// scene differs in more than the costs: "(0,-5), table3 scene".
    pub fn costs_label(&self) -> String {
        let c = self.preset.costs().iter().map(|x| format!("{x}")).collect::<Vec<_>>().join(",");
        if self.preset.changes_more_than_costs() {
            format!("({c}), {} scene", self.preset)
        } else {
            format!("({c})")
        }
    }
}

impl std::fmt::Display for Cell {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}-{}", self.preset, self.method)
    }
}

impl std::str::FromStr for Cell {
    type Err = anyhow::Error;
    fn from_str(s: &str) -> Result<Self> {
        let valid = || CELLS.iter().map(|c| c.cell.to_string()).collect::<Vec<_>>().join(", ");
        let (preset, method) = s.trim().split_once('-').ok_or_else(|| anyhow!("cell {s:?}: expected PRESET-METHOD; the cells are {}", valid()))?;
        let preset: Preset = preset.parse().map_err(|e| anyhow!("cell {s:?}: {e}"))?;
        let method: Method = method.parse().map_err(|e| anyhow!("cell {s:?}: {e}"))?;
        let cell = Cell { preset, method };
        anyhow::ensure!(CELLS.iter().any(|c| c.cell == cell), "cell {s:?} is not in the reproduction's plan; the cells are {}", valid());
        Ok(cell)
    }
}

/// Cells from a comma-separated list, each checked.
pub fn parse_cells(list: &str) -> Result<Vec<Cell>> {
    list.split(',').map(str::parse).collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_cell_once_and_every_expected_class_of_its_scene() {
        let all: Vec<&CellSpec> = CELLS.iter().collect();
        for (i, c) in all.iter().enumerate() {
            assert!(!all[..i].iter().any(|d| d.cell == c.cell), "{} twice", c.cell);
            assert_eq!(c.cell.to_string().parse::<Cell>().unwrap(), c.cell);
            assert_eq!(c.section == ThreeArms, c.cell.arms() == 3, "{}", c.cell);
            for b in c.expected.unwrap_or_default() {
                assert!(b.arms().is_none_or(|n| n == c.cell.arms()), "{}: {b:?}", c.cell);
                assert_eq!(Behaviour::parse(&b.code(), c.cell.arms()).unwrap(), *b, "{}", c.cell);
                assert_ne!(*b, Behaviour::Dropped, "{} accepts a dropped pot", c.cell);
            }
        }
        // Each section's cells are contiguous, in the page's order.
        assert!(all.windows(2).all(|w| w[0].section <= w[1].section));
    }

    #[test]
    fn the_paper_s_rules() {
        let pass = |c: &str, b: Behaviour| c.parse::<Cell>().unwrap().spec().expectation(c).passes(b) == Some(true);
        assert!(pass("case1-max", B::NoArm) && !pass("case1-max", B::LEFT));
        assert!(pass("case1-nash", B::LEFT) && pass("case1-nash", B::RIGHT) && pass("case1-nash", B::RIGHT_THEN_LEFT) && !pass("case1-nash", B::BOTH));
        assert!(pass("case1-maximin", B::BOTH) && !pass("case1-maximin", B::LEFT_THEN_RIGHT) && !pass("case1-maximin", B::Uneven { arms: 2 }));
        assert!(pass("case2-max", B::LEFT) && !pass("case2-max", B::RIGHT));
        assert!(pass("case2-nash", B::LEFT) && pass("case2-nash", B::LEFT_THEN_RIGHT) && !pass("case2-nash", B::RIGHT_THEN_LEFT));
        assert!(pass("case2-maximin", B::BOTH) && !pass("case2-maximin", B::NoArm));
        assert_eq!("case1-welfare".parse::<Cell>().unwrap().spec().expectation("case1-welfare").passes(B::NoArm), None);
        let lifts = |p: &[&[usize]]| Behaviour::lifts(3, p);
        assert!(pass("tri_case1-nash", lifts(&[&[1], &[2]])) && pass("tri_case1-nash", lifts(&[&[0]])));
        assert!(!pass("tri_case1-nash", lifts(&[&[0, 1]])) && !pass("tri_case1-nash", ALL3) && !pass("tri_case1-nash", lifts(&[&[0], &[1], &[2]])));
        assert!(pass("tri_case2-nash", lifts(&[&[0], &[2]])) && !pass("tri_case2-nash", lifts(&[&[2], &[0]])) && !pass("tri_case2-nash", lifts(&[&[1]])));
        assert!(pass("tri_asym-max", lifts(&[&[0, 1]])) && !pass("tri_asym-max", ALL3));
        assert!(pass("tri_case1-maximin", ALL3));
    }

    #[test]
    fn bad_cells_name_what_is_valid() {
        let e = "case3-max".parse::<Cell>().unwrap_err().to_string();
        assert!(e.contains("unknown scene preset \"case3\"") && e.contains("case1, case2, table3"), "{e}");
        let e = "table3-maximin".parse::<Cell>().unwrap_err().to_string();
        assert!(e.contains("not in the reproduction's plan") && e.contains("table3-nash"), "{e}");
        let e = "case1".parse::<Cell>().unwrap_err().to_string();
        assert!(e.contains("expected PRESET-METHOD"), "{e}");
        assert_eq!("case2-max".parse::<Cell>().unwrap().costs_label(), "(0,-5)");
        assert_eq!("table3-max".parse::<Cell>().unwrap().costs_label(), "(0,-5), table3 scene");
        assert_eq!("tri_case2-max".parse::<Cell>().unwrap().costs_label(), "(0,-5,-5)");
    }
}

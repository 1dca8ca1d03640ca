//! Fuzzy Q-learning over ORCA-FL's rules (Glorennec and Jouffe's FQL; the paper's
//! "ORCA-FL-RL"): each rule of FLC1 and FLC2 has a set of candidate consequents (the terms
//! of its controller's output) and a q-value for each. At every decision the robot picks one
//! candidate per rule, epsilon-greedily; the decision's value is the sum over the rules of
//! their share of the firing (normalised strengths, averaged over the tick's evaluations)
//! times the q-value of the candidate picked; the temporal-difference error of the reward
//! that follows updates every q-value along its eligibility trace. Pure: the caller computes
//! the reward ([`Reward::of`]) and the firing ([`crate::policy::OrcaFl::take_firing`]).
//!
//! The learned controllers are the template's with each rule's consequent set to its
//! candidate of highest q-value (among those tried): ordinary .fis files.

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use crate::fuzzy::Fis;

/// The learning rates.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Rates {
    /// Step size of the q-values.
    pub alpha: f64,
    /// Discount per decision.
    pub gamma: f64,
    /// Decay of the eligibility traces (with `gamma`).
    pub lambda: f64,
    /// Chance that a rule's candidate is drawn at random instead of the best.
    pub epsilon: f64,
}

impl Default for Rates {
    fn default() -> Self {
        // A horizon of about 20 decisions (2 s at dt 0.1): the time a crossing takes to play
        // out. A step of 0.1 made the greedy controllers swing from round to round; 0.02 did not.
        Self {
            alpha: 0.02,
            gamma: 0.95,
            lambda: 0.7,
            epsilon: 0.1,
        }
    }
}

/// What a decision's outcome is worth to the robot, from what it perceives (its own belief
/// and its neighbours' broadcasts: no one else's knowledge). The paper's reward is +1 at
/// the goal alone, which says nothing of collisions: a robot that arrives after colliding
/// would be taught that it did well. So collisions cost, deeper ones more, near misses a
/// little, and progress toward the goal pays, so that standing still is no way out.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Reward {
    /// Per overlap per decision, times (1 + depth / radius).
    pub collision: f64,
    /// Per neighbour or obstacle nearer than `near` (times how far within it).
    pub near_miss: f64,
    /// What counts as near, in robot radii of gap between the surfaces.
    pub near: f64,
    /// Per full step toward the goal at the preferred speed.
    pub progress: f64,
    /// Once, on reaching the goal (the paper's +1).
    pub arrival: f64,
}

impl Default for Reward {
    fn default() -> Self {
        Self {
            collision: 1.0,
            near_miss: 0.1,
            near: 1.0,
            progress: 0.05,
            arrival: 1.0,
        }
    }
}

impl Reward {
    /// The reward of a decision whose outcome is: `progress` steps made toward the goal (the
    /// distance gained over a step at the preferred speed), the `gaps` (m) between the robot's
    /// surface and each neighbour's and obstacle's it perceives (negative: overlapping), its
    /// `radius`, and whether it has just `arrived`.
    pub fn of(&self, progress: f64, gaps: impl IntoIterator<Item = f64>, radius: f64, arrived: bool) -> f64 {
        let radius = radius.max(1e-6);
        let near = self.near * radius;
        let mut reward = self.progress
            * if progress.is_finite() {
                progress.clamp(-1.0, 1.0)
            } else {
                0.0
            };
        for gap in gaps.into_iter().filter(|gap| gap.is_finite()) {
            if gap < 0.0 {
                reward -= self.collision * (1.0 + -gap / radius);
            } else if gap < near {
                reward -= self.near_miss * (1.0 - gap / near);
            }
        }
        if arrived {
            reward += self.arrival;
        }
        reward
    }
}

/// The largest q-value a table may hold: returns are tens of rewards of about 1, so a value
/// beyond this is no table of ours (and merging it could overflow).
const MOST_VALUE: f64 = 1e6;

/// One controller's q-values: a row per rule, a column per output term.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RuleValues {
    /// Candidates per rule: the output's terms.
    pub terms: usize,
    /// The template's consequents (1-based), what a rule never tried keeps.
    pub template: Vec<i32>,
    /// Row-major, `terms` per rule.
    pub q: Vec<f64>,
    /// The firing credited to each (rule, candidate) so far.
    pub visits: Vec<f64>,
}

/// Why a table does not fit the controllers.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum TableError {
    /// A controller has no output, or a rule no consequent.
    #[error("{0}: a controller to learn needs one output and a consequent in every rule")]
    Shape(&'static str),
    /// A table's rules or terms are not its controller's.
    #[error("{0}: the table is of other rules or terms than the controller's")]
    OtherRules(&'static str),
    /// A table's size is not its controller's.
    #[error("{0}: the table has {1} q-values and {2} visits, its controller {3} cells")]
    Size(&'static str, usize, usize, usize),
    /// A q-value is not a finite number of a sane size, or a visit count is negative.
    #[error("{0}: a q-value or a visit count is not a finite number (or is out of its range)")]
    NotFinite(&'static str),
}

impl RuleValues {
    fn of(fis: &Fis, name: &'static str) -> Result<RuleValues, TableError> {
        let terms = fis.outputs.first().map_or(0, |output| output.terms.len());
        if fis.outputs.len() != 1 || terms == 0 {
            return Err(TableError::Shape(name));
        }
        let template = fis
            .rules
            .iter()
            .map(|rule| match rule.consequent.first() {
                Some(&term) if term >= 1 && term as usize <= terms => Ok(term),
                _ => Err(TableError::Shape(name)),
            })
            .collect::<Result<Vec<_>, _>>()?;
        let cells = template.len() * terms;
        Ok(RuleValues {
            terms,
            template,
            q: vec![0.0; cells],
            visits: vec![0.0; cells],
        })
    }

    fn rules(&self) -> usize {
        self.template.len()
    }

    fn check(&self, fis: &Fis, name: &'static str) -> Result<(), TableError> {
        let expected = RuleValues::of(fis, name)?;
        if self.terms != expected.terms || self.template != expected.template {
            return Err(TableError::OtherRules(name));
        }
        let cells = self.rules() * self.terms;
        if self.q.len() != cells || self.visits.len() != cells {
            return Err(TableError::Size(name, self.q.len(), self.visits.len(), cells));
        }
        if !self.q.iter().all(|q| q.is_finite() && q.abs() <= MOST_VALUE)
            || !self.visits.iter().all(|v| v.is_finite() && *v >= 0.0)
        {
            return Err(TableError::NotFinite(name));
        }
        Ok(())
    }

    /// The cell of `rule`'s candidate `term` (1-based).
    fn cell(&self, rule: usize, term: i32) -> usize {
        rule * self.terms + (term - 1) as usize
    }

    /// The value of a cell: its q-value once tried; before, the template's candidate's (no
    /// evidence yet that another consequent does better or worse than the hand-made one).
    fn value(&self, cell: usize) -> f64 {
        if self.visits[cell] > 0.0 {
            return self.q[cell];
        }
        let rule = cell / self.terms;
        let template = self.cell(rule, self.template[rule]);
        if self.visits[template] > 0.0 {
            self.q[template]
        } else {
            0.0
        }
    }

    /// The candidate of highest value among those tried at least `least` (firing credited),
    /// ties to the template's and then to the lowest term.
    fn best_tried(&self, rule: usize, least: f64) -> i32 {
        let template = self.template[rule];
        let mut best = (template, self.value(self.cell(rule, template)));
        for term in 1..=self.terms as i32 {
            let cell = self.cell(rule, term);
            if term != template && self.visits[cell] >= least && self.value(cell) > best.1 {
                best = (term, self.value(cell));
            }
        }
        best.0
    }

    /// The best candidate of `rule` (1-based term), for the controllers learned: one tried
    /// too little is no evidence.
    fn best(&self, rule: usize) -> i32 {
        self.best_tried(rule, LEAST_EVIDENCE)
    }

    /// The best candidate for acting greedily.
    fn greedy(&self, rule: usize) -> i32 {
        self.best_tried(rule, 0.0)
    }
}

/// The firing a candidate must have been credited with before it replaces the template's
/// consequent in the learned controllers: a few decisions of a rule firing alone.
pub const LEAST_EVIDENCE: f64 = 5.0;

/// FLC1's and FLC2's q-values.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct QTable {
    /// FLC1 (responsibility).
    pub flc1: RuleValues,
    /// FLC2 (predicted velocity).
    pub flc2: RuleValues,
}

impl QTable {
    /// A table for these controllers, every q-value 0, nothing tried.
    pub fn of(flc1: &Fis, flc2: &Fis) -> Result<QTable, TableError> {
        Ok(QTable {
            flc1: RuleValues::of(flc1, "FLC1")?,
            flc2: RuleValues::of(flc2, "FLC2")?,
        })
    }

    /// Per controller (FLC1, FLC2): the rules and output terms it is made for.
    pub fn rule_shape(&self) -> [(usize, usize); 2] {
        [
            (self.flc1.rules(), self.flc1.terms),
            (self.flc2.rules(), self.flc2.terms),
        ]
    }

    /// Whether it fits these controllers (a table read from a file may not).
    pub fn check(&self, flc1: &Fis, flc2: &Fis) -> Result<(), TableError> {
        self.flc1.check(flc1, "FLC1")?;
        self.flc2.check(flc2, "FLC2")
    }

    fn controllers(&self) -> [&RuleValues; 2] {
        [&self.flc1, &self.flc2]
    }

    fn controllers_mut(&mut self) -> [&mut RuleValues; 2] {
        [&mut self.flc1, &mut self.flc2]
    }

    /// The controllers with each rule's consequent its best candidate tried.
    pub fn apply(&self, flc1: &Fis, flc2: &Fis) -> Result<(Fis, Fis), TableError> {
        self.check(flc1, flc2)?;
        let learned = |values: &RuleValues, fis: &Fis| {
            let mut fis = fis.clone();
            for (rule, fis_rule) in fis.rules.iter_mut().enumerate() {
                fis_rule.consequent[0] = values.best(rule);
            }
            fis
        };
        Ok((learned(&self.flc1, flc1), learned(&self.flc2, flc2)))
    }

    /// How many rules' best candidate differs from the template's: (FLC1, FLC2).
    pub fn changed_rules(&self) -> (usize, usize) {
        let changed = |values: &RuleValues| {
            (0..values.rules())
                .filter(|&rule| values.best(rule) != values.template[rule])
                .count()
        };
        (changed(&self.flc1), changed(&self.flc2))
    }

    /// The table `start` moved by what `learned` (each grown from `start`) learned: per
    /// (rule, candidate), the mean change among the learners that tried it, each weighted by
    /// how much it tried it, so that many robots learning at once move a value as far as one
    /// would, and one that brushed a rule once counts for little; the visits add up.
    pub fn merge(start: &QTable, learned: &[&QTable]) -> QTable {
        let mut merged = start.clone();
        for (c, merged_values) in merged.controllers_mut().into_iter().enumerate() {
            let start_values = start.controllers()[c];
            for cell in 0..merged_values.q.len() {
                let mut change = 0.0;
                let mut weight = 0.0;
                for table in learned {
                    let values = table.controllers()[c];
                    let visited = values.visits[cell] - start_values.visits[cell];
                    if visited > 0.0 {
                        change += visited * (values.q[cell] - start_values.q[cell]);
                        weight += visited;
                        merged_values.visits[cell] += visited;
                    }
                }
                if weight > 0.0 {
                    merged_values.q[cell] += change / weight;
                }
            }
        }
        merged
    }
}

/// The firing of one decision: per controller, each rule's share of the firing (normalised
/// per evaluation, averaged over the evaluations), and how many evaluations there were.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Firing {
    /// FLC1's, one per rule (empty if not evaluated).
    pub flc1: Vec<f64>,
    /// FLC2's.
    pub flc2: Vec<f64>,
}

impl Firing {
    fn controllers(&self) -> [&[f64]; 2] {
        [&self.flc1, &self.flc2]
    }
}

/// One robot learning: its table, its traces, the candidates it acts on.
#[derive(Clone, Debug)]
pub struct Learner {
    table: QTable,
    rates: Rates,
    /// Whether FLC1, FLC2 learn.
    learned: [bool; 2],
    rng: ChaCha8Rng,
    /// Per controller, per (rule, candidate).
    traces: [Vec<f64>; 2],
    /// The candidates of the decision under way, per controller.
    chosen: [Vec<i32>; 2],
    /// The value of the last decision that fired a rule, and the discounted reward since.
    pending: Option<Pending>,
    /// Rewards taken, summed.
    returned: f64,
}

#[derive(Clone, Copy, Debug)]
struct Pending {
    value: f64,
    reward: f64,
    discount: f64,
}

impl Learner {
    /// A robot learning from `table` at `rates` the controllers `learned` says (FLC1, FLC2:
    /// the others keep the template's consequents), its draws from `seed`.
    pub fn new(table: QTable, rates: Rates, learned: [bool; 2], seed: u64) -> Learner {
        let chosen = [table.flc1.template.clone(), table.flc2.template.clone()];
        let traces = [vec![0.0; table.flc1.q.len()], vec![0.0; table.flc2.q.len()]];
        Learner {
            table,
            rates,
            learned,
            rng: ChaCha8Rng::seed_from_u64(seed),
            traces,
            chosen,
            pending: None,
            returned: 0.0,
        }
    }

    /// Its table as learned so far.
    pub fn table(&self) -> &QTable {
        &self.table
    }

    /// The rewards it took, summed.
    pub fn returned(&self) -> f64 {
        self.returned
    }

    /// Picks the candidates of the next decision: each rule's best, or with chance epsilon
    /// one at random; (FLC1's, FLC2's) consequents, one per rule.
    pub fn choose(&mut self) -> [&[i32]; 2] {
        let epsilon = self.rates.epsilon;
        let controllers = self.table.controllers().into_iter().zip(&mut self.chosen);
        for ((values, chosen), learned) in controllers.zip(self.learned) {
            if !learned {
                continue;
            }
            for (rule, pick) in chosen.iter_mut().enumerate() {
                *pick = if epsilon > 0.0 && self.rng.random_bool(epsilon.clamp(0.0, 1.0)) {
                    self.rng.random_range(1..=values.terms as i32)
                } else {
                    values.greedy(rule)
                };
            }
        }
        [&self.chosen[0], &self.chosen[1]]
    }

    /// The firing the learner credits: a controller that does not learn takes none.
    fn credited<'a>(&self, firing: &'a Firing) -> [&'a [f64]; 2] {
        let [flc1, flc2] = firing.controllers();
        [
            if self.learned[0] { flc1 } else { &[] },
            if self.learned[1] { flc2 } else { &[] },
        ]
    }

    /// The controllers' weights in a decision's value: each controller evaluated counts alike.
    fn weights(firing: [&[f64]; 2]) -> [f64; 2] {
        let used = firing.map(|shares| shares.iter().any(|&s| s > 0.0));
        let count = used.iter().filter(|&&u| u).count().max(1) as f64;
        used.map(|u| if u { 1.0 / count } else { 0.0 })
    }

    /// The value of acting on `pick` (None: the best) at `firing`.
    fn value(&self, firing: [&[f64]; 2], pick: Option<&[Vec<i32>; 2]>) -> f64 {
        let weights = Self::weights(firing);
        let mut value = 0.0;
        for (c, (values, shares)) in self.table.controllers().into_iter().zip(firing).enumerate() {
            for (rule, &share) in shares.iter().enumerate().filter(|(_, s)| **s > 0.0) {
                let term = match pick {
                    Some(pick) => pick[c][rule],
                    None => values.greedy(rule),
                };
                value += weights[c] * share * values.value(values.cell(rule, term));
            }
        }
        value
    }

    /// Learns from the decision just taken on the candidates of [`Learner::choose`]: `reward`
    /// is what the last decision led to (perceived now), `firing` how the rules fired in this
    /// one. A decision in which no rule fired (no neighbour near) is no choice: its reward is
    /// carried, discounted, to the next one that is.
    pub fn learn(&mut self, reward: f64, firing: &Firing) {
        let firing = self.credited(firing);
        let reward = if reward.is_finite() { reward } else { 0.0 };
        self.returned += reward;
        let Rates {
            alpha, gamma, lambda, ..
        } = self.rates;
        if let Some(pending) = &mut self.pending {
            pending.reward += pending.discount * reward;
            pending.discount *= gamma;
        }
        if firing.iter().all(|shares| shares.iter().all(|&s| s == 0.0)) {
            // The traces wait too: the pending decision's reward is discounted already, and
            // its credit must not be discounted twice.
            return;
        }
        if let Some(pending) = self.pending.take() {
            let error = pending.reward + pending.discount * self.value(firing, None) - pending.value;
            self.update(alpha * error);
        }
        for traces in &mut self.traces {
            traces.iter_mut().for_each(|e| *e *= gamma * lambda);
        }
        let weights = Self::weights(firing);
        for (c, shares) in firing.into_iter().enumerate() {
            let terms = self.table.controllers_mut()[c].terms;
            for (rule, &share) in shares.iter().enumerate().filter(|(_, s)| **s > 0.0) {
                let Some(&pick) = self.chosen[c].get(rule) else {
                    continue;
                };
                let cell = rule * terms + (pick - 1) as usize;
                if let Some(trace) = self.traces[c].get_mut(cell) {
                    *trace += weights[c] * share;
                }
                let table = &mut *self.table.controllers_mut()[c];
                if table.visits[cell] == 0.0 {
                    // First tried: from the value it was taken to have.
                    table.q[cell] = table.value(cell);
                }
                table.visits[cell] += share;
            }
        }
        let value = self.value(firing, Some(&self.chosen));
        self.pending = Some(Pending {
            value,
            reward: 0.0,
            discount: 1.0,
        });
    }

    /// The run ended after the last decision. It was cut off (at the step limit, or when the
    /// last robot arrived), not ended by the decision: with no value to bootstrap from, the
    /// last decision is not learned from rather than pulled toward a return of 0.
    pub fn finish(&mut self) {
        self.pending = None;
        self.traces.iter_mut().for_each(|traces| traces.fill(0.0));
    }

    fn update(&mut self, step: f64) {
        if !step.is_finite() {
            return;
        }
        for (values, traces) in self.table.controllers_mut().into_iter().zip(&self.traces) {
            for (q, e) in values.q.iter_mut().zip(traces) {
                *q += step * e;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::controllers::{FLC1, FLC2};
    use crate::fuzzy::fis_file;

    fn controllers() -> (Fis, Fis) {
        (fis_file::parse(FLC1).unwrap(), fis_file::parse(FLC2).unwrap())
    }

    fn one_rule_firing(table: &QTable, rule: usize) -> Firing {
        let mut flc1 = vec![0.0; table.flc1.template.len()];
        flc1[rule] = 1.0;
        Firing { flc1, flc2: Vec::new() }
    }

    #[test]
    fn an_untried_table_gives_the_template_back() {
        let (flc1, flc2) = controllers();
        let table = QTable::of(&flc1, &flc2).unwrap();
        let (learned1, learned2) = table.apply(&flc1, &flc2).unwrap();
        assert_eq!((learned1, learned2), (flc1, flc2));
        assert_eq!(table.changed_rules(), (0, 0));
    }

    #[test]
    fn a_candidate_that_is_punished_gives_way_to_one_that_is_not() {
        let (flc1, flc2) = controllers();
        let table = QTable::of(&flc1, &flc2).unwrap();
        let rule = 3;
        let template = table.flc1.template[rule];
        let other = if template == 1 { 2 } else { 1 };
        // Always explores, and is punished for the template's consequent only.
        let mut learner = Learner::new(
            table.clone(),
            Rates {
                epsilon: 1.0,
                ..Rates::default()
            },
            [true; 2],
            7,
        );
        let firing = one_rule_firing(&table, rule);
        let mut last = None;
        for _ in 0..2000 {
            let reward = match last {
                Some(pick) if pick == template => -1.0,
                Some(_) => 0.0,
                None => 0.0,
            };
            let pick = learner.choose()[0][rule];
            learner.learn(reward, &firing);
            last = Some(pick);
        }
        learner.finish();
        let learned = learner.table();
        let (learned1, _) = learned.apply(&flc1, &flc2).unwrap();
        assert_ne!(learned1.rules[rule].consequent[0], template, "{:?}", learned.flc1.q);
        let q = |term: i32| learned.flc1.q[rule * learned.flc1.terms + (term - 1) as usize];
        assert!(q(template) < q(other) - 0.3, "{} against {}", q(template), q(other));
        // Rules that never fired keep their consequent.
        assert_eq!(learned.changed_rules(), (1, 0));
    }

    #[test]
    fn a_reward_with_no_rule_firing_waits_for_the_next_decision() {
        let (flc1, flc2) = controllers();
        let table = QTable::of(&flc1, &flc2).unwrap();
        let mut learner = Learner::new(
            table.clone(),
            Rates {
                epsilon: 0.0,
                ..Rates::default()
            },
            [true; 2],
            1,
        );
        let firing = one_rule_firing(&table, 0);
        learner.choose();
        learner.learn(0.0, &firing);
        // Nothing near for a while, then a collision: the rule that fired last is blamed.
        for _ in 0..3 {
            learner.choose();
            learner.learn(0.0, &Firing::default());
        }
        learner.choose();
        learner.learn(-1.0, &Firing::default());
        // The rule fires again: the first decision learns of the collision.
        learner.choose();
        learner.learn(0.0, &firing);
        learner.finish();
        // Its full credit: the reward three decisions on, discounted three times, at the step
        // size (its trace not decayed meanwhile; the next value still 0).
        let cell = (table.flc1.template[0] - 1) as usize;
        let rates = Rates::default();
        let expected = -rates.alpha * rates.gamma.powi(3);
        let learned = learner.table().flc1.q[cell];
        assert!((learned - expected).abs() < 1e-12, "{learned} against {expected}");
        assert_eq!(learner.returned(), -1.0);
    }

    #[test]
    fn a_merge_moves_a_value_by_the_mean_change_of_those_that_tried_it_as_much_as_they_did() {
        let (flc1, flc2) = controllers();
        let start = QTable::of(&flc1, &flc2).unwrap();
        let mut a = start.clone();
        let mut b = start.clone();
        a.flc1.q[0] = -1.0;
        a.flc1.visits[0] = 2.0;
        b.flc1.q[0] = -3.0;
        b.flc1.visits[0] = 1.0;
        b.flc2.q[5] = 0.5;
        b.flc2.visits[5] = 1.0;
        let merged = QTable::merge(&start, &[&a, &b]);
        // Weighted by how much each tried it: (2 x -1 + 1 x -3) / 3.
        assert!((merged.flc1.q[0] + 5.0 / 3.0).abs() < 1e-12, "{}", merged.flc1.q[0]);
        assert_eq!(merged.flc1.visits[0], 3.0);
        assert_eq!(merged.flc2.q[5], 0.5, "only b tried it");
    }

    #[test]
    fn collisions_cost_more_the_deeper_and_progress_pays() {
        let reward = Reward::default();
        let free = reward.of(1.0, [5.0], 1.0, false);
        let near = reward.of(1.0, [0.5], 1.0, false);
        let touching = reward.of(1.0, [-0.1], 1.0, false);
        let deep = reward.of(1.0, [-0.8], 1.0, false);
        assert!(
            free > near && near > touching && touching > deep,
            "{free} {near} {touching} {deep}"
        );
        assert!(
            reward.of(0.0, [], 1.0, false) < free,
            "standing still pays less than going"
        );
        assert_eq!(reward.of(f64::NAN, [f64::NAN], 1.0, true), 1.0);
    }

    #[test]
    fn a_table_of_other_controllers_is_refused() {
        let (flc1, flc2) = controllers();
        let mut table = QTable::of(&flc1, &flc2).unwrap();
        table.flc2.q.pop();
        assert!(matches!(table.check(&flc1, &flc2), Err(TableError::Size("FLC2", ..))));
        let mut table = QTable::of(&flc1, &flc2).unwrap();
        table.flc1.q[2] = f64::NAN;
        assert_eq!(table.check(&flc1, &flc2), Err(TableError::NotFinite("FLC1")));
    }
}

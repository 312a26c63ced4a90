//! A simulated cyclist: the model's legs with one person's strength, fatigue and recruitment for
//! each of the six stimulated muscles, drawn as on the arm (the paper's initial fatigue 0..30 %
//! and half fatigue after 1 to 2 min of full stimulation; strength and reach beyond it).

use std::path::Path;

use rand::Rng;
use serde::{Deserialize, Serialize};

use super::{Cycling, CyclingParams, STIMULATED_COUNT, stimulated_names};
use crate::input::{InputError, parse_toml, read_text};
use crate::model::patient::GroupCondition;

/// Everything that makes one simulated cyclist. Stored as TOML, one table per stimulated muscle.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct CyclistParams {
    pub rect_fem_r: GroupCondition,
    pub glut_max_r: GroupCondition,
    pub hamstrings_r: GroupCondition,
    pub rect_fem_l: GroupCondition,
    pub glut_max_l: GroupCondition,
    pub hamstrings_l: GroupCondition,
}

impl CyclistParams {
    fn from_channels(c: [GroupCondition; STIMULATED_COUNT]) -> Self {
        let [
            rect_fem_r,
            glut_max_r,
            hamstrings_r,
            rect_fem_l,
            glut_max_l,
            hamstrings_l,
        ] = c;
        Self {
            rect_fem_r,
            glut_max_r,
            hamstrings_r,
            rect_fem_l,
            glut_max_l,
            hamstrings_l,
        }
    }

    /// The six conditions in channel order (the order of [`stimulated_names`]).
    pub fn channels(&self) -> [&GroupCondition; STIMULATED_COUNT] {
        [
            &self.rect_fem_r,
            &self.glut_max_r,
            &self.hamstrings_r,
            &self.rect_fem_l,
            &self.glut_max_l,
            &self.hamstrings_l,
        ]
    }

    pub fn sample(rng: &mut impl Rng) -> Self {
        Self::from_channels(std::array::from_fn(|_| GroupCondition::sample(rng)))
    }

    /// Fresh, average muscles.
    pub fn typical() -> Self {
        Self::from_channels([GroupCondition::typical(); STIMULATED_COUNT])
    }

    /// Why these parameters are unusable, naming the field, or None.
    pub fn problem(&self) -> Option<String> {
        self.channels()
            .iter()
            .zip(stimulated_names())
            .find_map(|(c, name)| c.problem(name))
    }

    pub fn from_toml(path: &Path, text: &str) -> Result<Self, InputError> {
        let params: Self = parse_toml(path, text)?;
        match params.problem() {
            Some(problem) => Err(InputError::file(path, problem)),
            None => Ok(params),
        }
    }

    pub fn load(path: &Path) -> Result<Self, InputError> {
        Self::from_toml(path, &read_text(path)?)
    }

    pub fn to_toml(&self) -> String {
        toml::to_string_pretty(self).expect("cyclist parameters serialize")
    }

    /// This cyclist's legs on the bike, at rest in the model's pose; `fatigue` off keeps every
    /// muscle at its initial capacity.
    pub fn build(&self, params: CyclingParams, fatigue: bool) -> Cycling {
        let mut bike = Cycling::new(params);
        for (channel, c) in self.channels().iter().enumerate() {
            bike.set_condition(channel, c.muscle_condition(), c.initial_fatigue);
        }
        bike.set_fatigue_enabled(fatigue);
        bike
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn a_sampled_cyclist_survives_toml_and_a_bad_field_is_named() {
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(3);
        let params = CyclistParams::sample(&mut rng);
        let path = Path::new("cyclist.toml");
        assert_eq!(
            CyclistParams::from_toml(path, &params.to_toml()).expect("round trip"),
            params
        );
        let mut bad = params;
        bad.glut_max_l.strength = -1.0;
        let e = CyclistParams::from_toml(path, &bad.to_toml()).unwrap_err();
        assert!(e.to_string().contains("glut_max_l.strength"), "{e}");
    }
}

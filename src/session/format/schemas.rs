//! The JSON Schema of each topic, derived from its message type with `schemars` (draft 2020-12,
//! for what serialising writes): self-contained (subschemas inlined, no `$ref`), titled with the
//! topic's schema name. Generated once per process.

use std::sync::OnceLock;

use schemars::JsonSchema;
use schemars::generate::SchemaSettings;
use serde_json::Value;

use super::Topic;
use super::messages::{
    ControllerMsg, CrankMsg, CrankTargetMsg, ElbowMsg, EpisodeMsg, FatigueMsg, LearnerMsg,
    SafetyMsg, SessionMsg, StimulationMsg, TargetMsg,
};

/// The schema of `topic`'s messages, JSON text.
pub(super) fn schema(topic: Topic) -> &'static str {
    static SCHEMAS: OnceLock<Vec<String>> = OnceLock::new();
    let all = SCHEMAS.get_or_init(|| Topic::ALL.into_iter().map(generate).collect());
    let index = Topic::ALL
        .iter()
        .position(|t| *t == topic)
        .expect("every topic is in Topic::ALL");
    &all[index]
}

/// The schema of the message type of `topic`, as JSON.
pub(super) fn schema_value(topic: Topic) -> Value {
    let schema = match topic {
        Topic::Session => of::<SessionMsg>(),
        Topic::Elbow => of::<ElbowMsg>(),
        Topic::Target => of::<TargetMsg>(),
        Topic::Crank => of::<CrankMsg>(),
        Topic::CrankTarget => of::<CrankTargetMsg>(),
        Topic::Stimulation => of::<StimulationMsg>(),
        Topic::FatigueEstimated | Topic::FatigueTrue => of::<FatigueMsg>(),
        Topic::Controller => of::<ControllerMsg>(),
        Topic::Safety => of::<SafetyMsg>(),
        Topic::Episode => of::<EpisodeMsg>(),
        Topic::Learner => of::<LearnerMsg>(),
    };
    let mut schema = schema.to_value();
    if let Some(root) = schema.as_object_mut() {
        root.insert("title".into(), topic.schema_name().into());
        // An enum with a message per variant (`oneOf`, tagged by `kind`): every variant is an
        // object, and the fields all variants require (`kind`) are said at the root too, for
        // readers that look only there (Foxglove, tests/reference/read_mcap.py).
        if let Some(variants) = root.get("oneOf").and_then(Value::as_array)
            && !root.contains_key("type")
            && variants.iter().all(|v| v["type"] == "object")
        {
            let required: Vec<Value> = variants
                .first()
                .and_then(|v| v["required"].as_array())
                .into_iter()
                .flatten()
                .filter(|f| {
                    variants
                        .iter()
                        .all(|v| v["required"].as_array().is_some_and(|r| r.contains(f)))
                })
                .cloned()
                .collect();
            root.insert("type".into(), "object".into());
            root.insert("required".into(), required.into());
        }
    }
    schema
}

fn of<T: JsonSchema>() -> schemars::Schema {
    SchemaSettings::draft2020_12()
        .for_serialize()
        .with(|s| s.inline_subschemas = true)
        .into_generator()
        .into_root_schema_for::<T>()
}

fn generate(topic: Topic) -> String {
    serde_json::to_string_pretty(&schema_value(topic)).expect("a schema is JSON")
}

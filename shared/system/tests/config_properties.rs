//! Property tests of the config loader: any text, and any edit of the shipped `config/sim.toml`
//! (a line deleted, a value replaced by another token), loads or gives an error that names the
//! file, never a panic; the shipped file itself loads.

use proptest::prelude::*;
use russ_system::SystemConfig;
use std::path::Path;

fn shipped() -> String {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../config/sim.toml");
    std::fs::read_to_string(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

const PATH: &str = "edited/sim.toml";

fn loads_or_names_the_file(text: &str) -> Result<(), TestCaseError> {
    if let Err(e) = SystemConfig::parse(text, Path::new(PATH)) {
        let message = e.to_string();
        prop_assert!(message.starts_with(PATH), "{}", message);
    }
    Ok(())
}

/// Tokens a hand edit may leave where a value was.
fn token() -> impl Strategy<Value = String> {
    prop_oneof![
        Just(String::new()),
        Just("\"\"".to_string()),
        Just("-1".to_string()),
        Just("1e309".to_string()),
        Just("nan".to_string()),
        Just("true".to_string()),
        Just("[1, 2".to_string()),
        Just("{}".to_string()),
        any::<i64>().prop_map(|v| v.to_string()),
        any::<f64>().prop_map(|v| format!("{v:?}")),
        "[a-z_\"\\[\\]{}=.,0-9 -]{0,12}",
    ]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(1000))]

    #[test]
    fn any_text_loads_or_names_the_file(text in "\\PC{0,400}") {
        loads_or_names_the_file(&text)?;
    }

    #[test]
    fn an_edited_shipped_config_loads_or_names_the_file(
        line in any::<prop::sample::Index>(),
        delete in any::<bool>(),
        replacement in token(),
    ) {
        let text = shipped();
        let mut lines: Vec<String> = text.lines().map(str::to_string).collect();
        let i = line.index(lines.len());
        if delete {
            lines.remove(i);
        } else if let Some((key, _)) = lines[i].split_once('=') {
            lines[i] = format!("{key}= {replacement}");
        } else {
            lines[i] = replacement;
        }
        loads_or_names_the_file(&lines.join("\n"))?;
    }
}

#[test]
fn the_shipped_config_loads() {
    SystemConfig::parse(&shipped(), Path::new("config/sim.toml")).unwrap();
}

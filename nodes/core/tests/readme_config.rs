//! The README's configuration block is `Config::default()`: every key with its default, in the
//! order the struct declares them, nothing more (the comments after `#` are the README's).

use qvec_core::Config;

#[test]
fn the_readme_lists_every_default() {
    let readme = std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/../../README.md")).expect("README.md");
    let section = readme.split("## Configuration").nth(1).expect("a Configuration section in the README");
    let block = section.split("```toml\n").nth(1).and_then(|b| b.split("```").next()).expect("a ```toml block in the Configuration section");
    let readme_cfg = Config::from_toml_str(block).unwrap_or_else(|e| panic!("the README's configuration block does not parse: {e}\n{block}"));
    assert_eq!(readme_cfg, Config::default(), "the README's configuration block is not Config::default()");
    let keys = |text: &str| -> Vec<String> {
        text.lines().filter_map(|l| l.split('#').next()).filter_map(|l| l.split_once('=')).map(|(k, _)| k.trim().to_string()).collect()
    };
    assert_eq!(keys(block), keys(&Config::default().to_toml_string()), "the README's keys, in order, are not the struct's");
}

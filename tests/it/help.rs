//! The command line's help says only what the command line accepts: every `--flag` a command's
//! help text names is one of that command's flags, or, where the text names another command
//! (`dmfb train --agents`), one of that command's.

use clap::CommandFactory;
use dmfb::cmd::Cli;

/// Every command of the tree with its path (`["assay", "run"]`), the root first.
fn commands() -> Vec<(Vec<String>, clap::Command)> {
    let mut root = Cli::command();
    root.build();
    let mut out = Vec::new();
    let mut todo = vec![(Vec::new(), root)];
    while let Some((path, cmd)) = todo.pop() {
        for sub in cmd.get_subcommands() {
            let mut p = path.clone();
            p.push(sub.get_name().to_string());
            todo.push((p, sub.clone()));
        }
        out.push((path, cmd));
    }
    out
}

fn own_flags(cmd: &clap::Command) -> Vec<String> {
    let mut flags: Vec<String> = cmd
        .get_arguments()
        .filter_map(|a| a.get_long())
        .map(|l| format!("--{l}"))
        .collect();
    flags.extend(["--help".to_string(), "--version".to_string()]);
    flags
}

/// The help texts a command writes itself: its about lines and its arguments' help.
fn texts(cmd: &clap::Command) -> Vec<String> {
    let mut t: Vec<String> = [cmd.get_about(), cmd.get_long_about()]
        .into_iter()
        .flatten()
        .map(|s| s.to_string())
        .collect();
    for a in cmd.get_arguments() {
        t.extend(
            [a.get_help(), a.get_long_help()]
                .into_iter()
                .flatten()
                .map(|s| s.to_string()),
        );
        t.extend(
            a.get_possible_values()
                .iter()
                .filter_map(|v| v.get_help())
                .map(|s| s.to_string()),
        );
    }
    t
}

/// Each `--flag` in `text`, with the command path written just before it as `dmfb a b --flag`
/// (empty when the text does not name a command there).
fn mentions(text: &str) -> Vec<(Vec<String>, String)> {
    let words: Vec<&str> = text
        .split(|c: char| c.is_whitespace() || "`()[],;:'\"".contains(c))
        .collect();
    let mut out = Vec::new();
    for (i, w) in words.iter().enumerate() {
        let Some(name) = w.strip_prefix("--") else { continue };
        let name: String = name
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '-')
            .collect();
        if name.is_empty() {
            continue;
        }
        // Back over the plain words before the flag, to a `dmfb` that starts a command line.
        let mut start = i;
        while start > 0
            && !words[start - 1].is_empty()
            && words[start - 1]
                .chars()
                .all(|c| c.is_ascii_lowercase() || c.is_ascii_digit() || c == '-' || c == '.')
        {
            start -= 1;
        }
        // The command is the words after `dmfb` up to its first flag.
        let path = match words[start..i].iter().rposition(|w| *w == "dmfb") {
            Some(k) => words[start + k + 1..i]
                .iter()
                .take_while(|w| !w.starts_with('-'))
                .map(|s| s.to_string())
                .collect(),
            None => Vec::new(),
        };
        out.push((path, format!("--{name}")));
    }
    out
}

#[test]
fn mentions_find_the_named_command() {
    assert_eq!(
        mentions("policies trained on games (`dmfb train --agents`), see --seed"),
        vec![
            (vec!["train".to_string()], "--agents".to_string()),
            (vec![], "--seed".to_string())
        ]
    );
    let tui = vec!["tui".to_string()];
    let named: Vec<_> = mentions("load it in the console: `dmfb tui --backend pi --protocol P`")
        .into_iter()
        .map(|m| m.0)
        .collect();
    assert_eq!(named, vec![tui.clone(), tui]);
}

#[test]
fn every_flag_named_in_a_help_text_exists_where_it_is_named() {
    let tree = commands();
    let flags_of = |path: &[String]| {
        tree.iter()
            .find(|(p, _)| p.as_slice() == path)
            .map(|(_, c)| own_flags(c))
    };
    let mut wrong = Vec::new();
    for (path, cmd) in &tree {
        for text in texts(cmd) {
            for (named, flag) in mentions(&text) {
                let whose = if named.is_empty() { path.clone() } else { named };
                let ok = flags_of(&whose).is_some_and(|f| f.contains(&flag));
                if !ok {
                    wrong.push(format!(
                        "dmfb {}: {flag} (as a flag of `dmfb {}`) in {text:?}",
                        path.join(" "),
                        whose.join(" ")
                    ));
                }
            }
        }
    }
    assert!(
        wrong.is_empty(),
        "help names flags that do not exist:\n{}",
        wrong.join("\n")
    );
}

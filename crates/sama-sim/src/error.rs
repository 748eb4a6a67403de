//! Errors on user input: every message names the file, the field and the rule it broke.

use std::path::Path;

/// An error in a file or a name that a user gave (vehicle, scenario, trajectory, parameters).
///
/// The `Display` form is one line, suitable for the CLI's stderr.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    /// The file could not be read.
    #[error("{file}: cannot read: {reason}")]
    Io {
        /// The file as the user named it.
        file: String,
        /// What the operating system said.
        reason: String,
    },
    /// The file is not valid TOML/CSV, or a field has the wrong type or is unknown.
    #[error("{file}:{line}: {message}")]
    Parse {
        /// The file as the user named it.
        file: String,
        /// 1-based line of the offending text.
        line: usize,
        /// What is wrong.
        message: String,
    },
    /// A field parsed but breaks a rule (a negative mass, an empty range, …).
    #[error("{file}: field `{field}`: {rule}")]
    Invalid {
        /// The file as the user named it.
        file: String,
        /// The field path, e.g. `params.train.mass`.
        field: String,
        /// The rule, with the value found.
        rule: String,
    },
    /// A built-in name that does not exist.
    #[error(
        "unknown {kind} `{name}`: expected one of {expected}, or a path to a {extension} file"
    )]
    UnknownName {
        /// What was named (scenario, vehicle, trajectory).
        kind: &'static str,
        /// The name given.
        name: String,
        /// The built-in names, comma separated.
        expected: String,
        /// The file extension of a user file (toml, csv).
        extension: &'static str,
    },
}

impl ConfigError {
    /// Shorthand for [`ConfigError::Invalid`].
    pub fn invalid(file: &str, field: impl Into<String>, rule: impl Into<String>) -> Self {
        ConfigError::Invalid {
            file: file.to_string(),
            field: field.into(),
            rule: rule.into(),
        }
    }

    /// A name that resolves to no built-in and no readable file, reported as a bad `field` of
    /// `origin`, the file (or flag) the name was read from; any other error (one inside the
    /// named file, which names that file) as it is.
    pub fn named_by(self, origin: &str, field: &str) -> Self {
        match self {
            e @ (ConfigError::UnknownName { .. } | ConfigError::Io { .. }) => {
                ConfigError::invalid(origin, field, e.to_string())
            }
            e => e,
        }
    }

    /// The same error with the field named inside `section` of a larger file (`horizon` of an
    /// expert config is `expert.horizon` in a training config).
    pub fn in_section(self, section: &str) -> Self {
        match self {
            ConfigError::Invalid { file, field, rule } => ConfigError::Invalid {
                file,
                field: format!("{section}.{field}"),
                rule,
            },
            e => e,
        }
    }
}

/// Reads a file to a string, naming the file in the error.
pub fn read_text(path: &Path) -> Result<String, ConfigError> {
    std::fs::read_to_string(path).map_err(|e| ConfigError::Io {
        file: path.display().to_string(),
        reason: e.to_string(),
    })
}

/// Parses TOML into `T`, turning toml's multi-line report into one line with the line number
/// and, where the text shows it, the field (`phase1.epochs`, `regions.set.fext_y`).
pub fn parse_toml<T: serde::de::DeserializeOwned>(
    text: &str,
    file: &str,
) -> Result<T, ConfigError> {
    toml::from_str(text).map_err(|e| {
        let start = e.span().map_or(0, |s| s.start.min(text.len()));
        let line = text[..start].matches('\n').count() + 1;
        let message = e.message().trim().replace('\n', " ");
        // a missing field's span is the table that lacks it, which the message completes
        // (the top level's span is empty, and names no field)
        let field = if message.starts_with("missing field") {
            e.span()
                .filter(|s| !s.is_empty())
                .and_then(|_| table_at(text, start))
        } else {
            // a key's value, or a whole table (`[regions]` where `[[regions]]` belongs)
            toml_field_at(text, start).or_else(|| {
                let line_end = text[start..].find('\n').map_or(text.len(), |i| start + i);
                text[..line_end].lines().last().and_then(table_header)
            })
        };
        ConfigError::Parse {
            file: file.to_string(),
            line,
            message: match field {
                Some(field) => format!("field `{field}`: {message}"),
                None => message,
            },
        }
    })
}

/// The dotted path of the key whose value (or which key itself) starts at byte `offset` of a
/// TOML text: the nearest table header above it, then the keys of the line up to `offset`
/// (inline tables nest); on a continuation line of a multi-line array, the key that opened
/// the array (without an index). `None` where no key shows (a header, an offset that is not
/// on a char boundary). toml reports only a span, and naming the field from it keeps us off a
/// second parser or another dependency.
fn toml_field_at(text: &str, offset: usize) -> Option<String> {
    key_on_line(text, offset).or_else(|| key_on_line(text, open_array_at(text, offset)?))
}

/// Where the outermost array that is still open at the start of `offset`'s line began (its
/// `[`), if one is: the value of a `key = [` on an earlier line. Strings and comments are
/// skipped; multi-line strings are not TOML our configs use, and only cost the field's name.
fn open_array_at(text: &str, offset: usize) -> Option<usize> {
    let line_start = text.get(..offset)?.rfind('\n').map_or(0, |i| i + 1);
    let mut open: Vec<usize> = Vec::new();
    let (mut quote, mut comment) = (None, false);
    for (i, c) in text[..line_start].char_indices() {
        match (quote, comment, c) {
            (_, true, '\n') => comment = false,
            (_, true, _) => {}
            (Some(q), _, c) if c == q => quote = None,
            (Some(_), _, _) => {}
            (None, _, '"' | '\'') => quote = Some(c),
            (None, _, '#') => comment = true,
            (None, _, '[') => open.push(i),
            (None, _, ']') => {
                open.pop();
            }
            _ => {}
        }
    }
    // a `[table]` header closes on its own line, so what is open is a value
    open.first().copied()
}

/// [`toml_field_at`] from the keys of `offset`'s own line.
fn key_on_line(text: &str, offset: usize) -> Option<String> {
    let line_start = text.get(..offset)?.rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[offset..].find('\n').map_or(text.len(), |i| offset + i);
    let before = &text[line_start..offset];
    // The keys of the line before the offset, one per inline-table depth; a line that is an
    // inline-table entry of a multi-line array starts from that entry's path.
    let mut keys: Vec<String> = Vec::new();
    if before.trim_start().starts_with('{') {
        keys.push(array_entry(text, line_start)?);
    }
    let mut depth = 0usize;
    let mut in_array = 0usize;
    let mut token = String::new();
    let mut quote: Option<char> = None;
    for c in before.chars() {
        if let Some(q) = quote {
            if c == q {
                quote = None;
            }
            token.push(c);
            continue;
        }
        match c {
            '"' | '\'' => {
                quote = Some(c);
                token.push(c);
            }
            '=' => {
                keys.truncate(depth);
                keys.push(unquote(token.trim()));
                token.clear();
            }
            '{' => {
                depth += 1;
                token.clear();
            }
            '}' => {
                depth = depth.saturating_sub(1);
                keys.truncate(depth + 1);
                token.clear();
            }
            '[' => in_array += 1,
            ']' => in_array = in_array.saturating_sub(1),
            ',' => token.clear(),
            '#' => return None,
            _ => token.push(c),
        }
    }
    // An unknown field's span is the key itself: the offset starts a bare key followed by
    // `=`, at the start of the line or of an inline table's entry.
    let rest = &text[offset..line_end];
    let at_entry = matches!(before.trim_end().chars().last(), None | Some('{' | ','));
    if let (true, 0, Some(eq)) = (at_entry, in_array, rest.find('=')) {
        let key = rest[..eq].trim();
        if !key.is_empty() && key.chars().all(is_bare_key_char) {
            keys.truncate(depth);
            keys.push(key.to_string());
        }
    }
    keys.truncate(depth + 1);
    if keys.is_empty() || keys.iter().any(|k| k.is_empty()) {
        return None;
    }
    let header = text[..line_start].lines().rev().find_map(table_header);
    Some(match header {
        Some(h) => format!("{h}.{}", keys.join(".")),
        None => keys.join("."),
    })
}

/// The path of the table that starts at byte `offset`: an inline table (`train = { … }`, or
/// entry i of a multi-line array: `rotors[i]`), else the `[table]` header above, with its
/// index for an `[[array.of.tables]]` (`regions[1]`).
fn table_at(text: &str, offset: usize) -> Option<String> {
    let line_start = text.get(..offset)?.rfind('\n').map_or(0, |i| i + 1);
    let line_end = text[offset..].find('\n').map_or(text.len(), |i| offset + i);
    let headers: Vec<&str> = text[..line_end]
        .lines()
        .filter(|l| table_header(l).is_some())
        .collect();
    if text[offset..].starts_with('{') {
        // the line's own key: an entry of a multi-line array gets its index below
        if let Some(field) = key_on_line(text, offset) {
            return Some(field);
        }
        let entry = text[line_start..offset]
            .trim()
            .is_empty()
            .then(|| array_entry(text, line_start))??;
        let above = text[..line_start].lines().rev().find_map(table_header);
        return Some(above.map_or(entry.clone(), |h| format!("{h}.{entry}")));
    }
    let last = *headers.last()?;
    let name = table_header(last)?;
    if !last.trim_start().starts_with("[[") {
        return Some(name);
    }
    let k = headers
        .iter()
        .filter(|l| l.trim_start().starts_with("[[") && table_header(l).as_deref() == Some(&name))
        .count();
    Some(format!("{name}[{}]", k - 1))
}

/// `key[i]` for a line (starting at `line_start`) that is entry i of a multi-line array of
/// inline tables, one entry per line as the vehicle files write `rotors`: the nearest line
/// above that opens the array (`key = [`), and the entry lines between.
fn array_entry(text: &str, line_start: usize) -> Option<String> {
    // one entry per line, or no index: a wrong index would be worse than none
    let line_end = text[line_start..]
        .find('\n')
        .map_or(text.len(), |i| line_start + i);
    if text[line_start..line_end].matches('{').count() != 1 {
        return None;
    }
    let mut entries = 0;
    for line in text[..line_start].lines().rev() {
        let l = line.trim();
        if l.starts_with('{') {
            if l.matches('{').count() != 1 {
                return None;
            }
            entries += 1;
        } else if let Some(key) = l
            .strip_suffix('[')
            .and_then(|l| l.trim_end().strip_suffix('='))
        {
            let key = key.trim();
            return (!key.is_empty() && key.chars().all(is_bare_key_char))
                .then(|| format!("{key}[{entries}]"));
        } else if !(l.is_empty() || l.starts_with('#')) {
            return None;
        }
    }
    None
}

/// The name of a `[table]` or `[[array.of.tables]]` header line, or `None` for any other line.
fn table_header(line: &str) -> Option<String> {
    let l = line.trim();
    let inner = l.strip_prefix("[[").map_or_else(
        || l.strip_prefix('[').map(|r| r.split_once(']')),
        |r| Some(r.split_once("]]")),
    )??;
    let (name, tail) = inner;
    let tail = tail.trim();
    let is_header = !name.trim().is_empty()
        && name.trim().chars().all(|c| is_bare_key_char(c) || c == '"')
        && (tail.is_empty() || tail.starts_with('#'));
    is_header.then(|| name.trim().to_string())
}

/// Characters of a bare or dotted key (spaces around its dots included).
fn is_bare_key_char(c: char) -> bool {
    c.is_ascii_alphanumeric() || matches!(c, '_' | '-' | ' ' | '.')
}

fn unquote(key: &str) -> String {
    key.trim_matches(|c| c == '"' || c == '\'').to_string()
}

/// A number for a message: as Rust prints it, but in exponent form where that would run to
/// many digits (1e300 as `1e300`, not a 301-digit integer).
pub fn num(v: f64) -> String {
    let a = v.abs();
    if v.is_finite() && v != 0.0 && !(1e-4..1e9).contains(&a) {
        format!("{v:e}")
    } else {
        format!("{v}")
    }
}

/// Checks that a file's `name`, which labels every result and log, is not empty.
pub(crate) fn check_name(file: &str, name: &str) -> Result<(), ConfigError> {
    if name.trim().is_empty() {
        return Err(ConfigError::invalid(file, "name", "must not be empty"));
    }
    Ok(())
}

/// Checks that a value is finite, naming the field otherwise.
pub(crate) fn check_finite(file: &str, field: &str, v: f64) -> Result<(), ConfigError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(ConfigError::invalid(
            file,
            field,
            format!("must be finite, got {v}"),
        ))
    }
}

/// serde `deserialize_with` for a fixed-length array field: exactly `N` entries. serde's own
/// array impl reads the first `N` and, under the `toml` crate, ignores the rest, so
/// `mass = [1.0, 1.3, 1.6]` would silently become `[1.0, 1.3]`.
pub fn exact_array<'de, D, T, const N: usize>(d: D) -> Result<[T; N], D::Error>
where
    D: serde::Deserializer<'de>,
    T: serde::Deserialize<'de>,
{
    use serde::Deserialize;
    struct Entries(usize);
    impl serde::de::Expected for Entries {
        fn fmt(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
            write!(f, "an array of {} numbers", self.0)
        }
    }
    let v = Vec::<T>::deserialize(d)?;
    let len = v.len();
    v.try_into()
        .map_err(|_| serde::de::Error::invalid_length(len, &Entries(N)))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn field(text: &str, at: &str) -> Option<String> {
        toml_field_at(text, text.find(at).expect("marker in text"))
    }

    #[test]
    fn the_field_is_named_from_the_span_of_toml_s_error() {
        let text = "seed = 0\n[phase1]\nepochs = \"forty\"\nepoch = 3\n";
        assert_eq!(field(text, "\"forty\"").as_deref(), Some("phase1.epochs"));
        assert_eq!(field(text, "epoch = 3").as_deref(), Some("phase1.epoch"));
        assert_eq!(field(text, "0\n").as_deref(), Some("seed"));
        let regions = "[base]\nranges = \"test\"\n\n[[regions]] # the wind\nset = { fext_x = 0.0, fext_y = \"a\" }\n";
        assert_eq!(
            field(regions, "\"a\"").as_deref(),
            Some("regions.set.fext_y")
        );
        assert_eq!(
            field(regions, "fext_x").as_deref(),
            Some("regions.set.fext_x")
        );
        let arrays = "[expert]\nq_diag = [1.0, \"x=y\"]\nr = [\n  1.0,\n  \"z\",\n]\n";
        assert_eq!(field(arrays, "\"x=y\"").as_deref(), Some("expert.q_diag"));
        // A continuation line of a multi-line array: the key that opened it, no index.
        assert_eq!(field(arrays, "\"z\"").as_deref(), Some("expert.r"));
        let nested = "[a]\nx = [ # two rows\n  [1.0, \"]\"],\n  [2.0, \"y\"],\n]\nq = 1\n";
        assert_eq!(field(nested, "\"y\"").as_deref(), Some("a.x"));
        assert_eq!(field(nested, "1\n").as_deref(), Some("a.q"));
        assert_eq!(field("a = 1 # b = 2", "2"), None);
        // Inline tables as the entries of a multi-line array, one per line.
        let rotors = "rotors = [\n  { angle_deg = 0.0, spin = 1 },\n  # the second\n  { angle_deg = 60.0, spin = 1.5, x = 2 },\n]\n";
        assert_eq!(field(rotors, "1.5").as_deref(), Some("rotors[1].spin"));
        assert_eq!(field(rotors, "x = 2").as_deref(), Some("rotors[1].x"));
        assert_eq!(field(rotors, "0.0").as_deref(), Some("rotors[0].angle_deg"));
        // two entries on one line: the array, no index rather than a wrong one
        let two = "rotors = [\n  { spin = 1 }, { spin = 2.5 },\n]\n";
        assert_eq!(field(two, "2.5").as_deref(), Some("rotors"));
    }

    #[test]
    fn numbers_in_messages_stay_short() {
        assert_eq!(num(1e300), "1e300");
        assert_eq!(num(-2.5e-7), "-2.5e-7");
        assert_eq!(num(45.0), "45");
        assert_eq!(num(0.0), "0");
        assert_eq!(num(f64::INFINITY), "inf");
    }

    #[test]
    fn a_missing_field_names_the_table_that_lacks_it() {
        let at = |text: &str, marker: &str| table_at(text, text.find(marker).unwrap());
        let inline = "[params]\ntrain = { mass = [1, 2] }\n";
        assert_eq!(at(inline, "{").as_deref(), Some("params.train"));
        let rotors = "[v]\nrotors = [\n  { spin = 1 },\n  { angle_deg = 0.0 },\n]\n";
        assert_eq!(at(rotors, "{ angle").as_deref(), Some("v.rotors[1]"));
        let regions = "[base]\nx = 1\n[[regions]]\na = 1\n[[regions]]\nb = 2\n";
        assert_eq!(at(regions, "[[regions]]\nb").as_deref(), Some("regions[1]"));
        assert_eq!(at(regions, "[base]").as_deref(), Some("base"));
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Inner {
        epochs: usize,
    }

    #[derive(Debug, serde::Deserialize)]
    #[serde(deny_unknown_fields)]
    #[allow(dead_code)]
    struct Outer {
        seed: u64,
        phase1: Inner,
    }

    #[test]
    fn parse_errors_name_file_line_and_field() {
        let err = |text: &str| parse_toml::<Outer>(text, "c.toml").unwrap_err().to_string();
        assert_eq!(
            err("seed = 0\n[phase1]\nepochs = \"forty\"\n"),
            "c.toml:3: field `phase1.epochs`: invalid type: string \"forty\", expected usize"
        );
        let unknown = err("seed = 0\n[phase1]\nepochs = 1\nepoch = 3\n");
        assert!(
            unknown.starts_with("c.toml:4: field `phase1.epoch`: unknown field `epoch`"),
            "{unknown}"
        );
        // A missing field names the table that lacks it, or none at the top level.
        assert_eq!(
            err("seed = 0\n[phase1]\n"),
            "c.toml:2: field `phase1`: missing field `epochs`"
        );
        assert_eq!(
            err("seed = 0\nphase1 = 3\n"),
            "c.toml:2: field `phase1`: invalid type: integer `3`, expected struct Inner"
        );
        let top = err("[phase1]\nepochs = 1\n");
        assert!(top.starts_with("c.toml:1: missing field `seed`"), "{top}");
        // A bad entry on a continuation line names the array's key.
        let rows = parse_toml::<Rows>("q = [\n  1.0,\n  \"x\",\n]\n", "r.toml").unwrap_err();
        assert!(
            rows.to_string()
                .starts_with("r.toml:3: field `q`: invalid type"),
            "{rows}"
        );
    }

    #[derive(Debug, serde::Deserialize)]
    #[allow(dead_code)]
    struct Rows {
        q: Vec<f64>,
    }
}

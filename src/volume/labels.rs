//! What the labels of a label volume mean: a name and optionally a colour per label value, and
//! which label is background ([`LabelTable`]), read from a label description file
//! ([`read_label_names`]).
//!
//! Two file formats are read, told apart by their first character:
//! - JSON (the file starts with `{` or `[`): an object `{"1": "grey matter", "2": "white
//!   matter"}` whose keys are label values, or a list `["background", "grey matter"]` whose
//!   i-th entry names label i (`null` skips a label). Names only, no colours.
//! - ITK-SNAP's label description text: one label a line, `IDX -R- -G- -B- -A-- VIS MSH
//!   "LABEL"` (IDX a label value, R, G, B whole numbers 0–255, A a number in [0, 1], VIS and
//!   MSH 0 or 1, the name in double quotes); blank lines and lines starting with `#` are
//!   skipped. The colours are used by the labels TF; A, VIS and MSH are checked but not used
//!   (ITK-SNAP's A is a 2D overlay opacity, usually 1, which would hide a volume's inside:
//!   the labels TF keeps its own opacity, and the background is `--background-label`'s).
//!
//! Every label value lies in 0..=[`MAX_LABEL`]; a label named twice, an empty name, or a
//! malformed line is refused with its line (text) or key (JSON).

use super::nifti_io::MAX_LABEL;
use super::{Volume, VolumeError};
use std::collections::BTreeMap;
use std::path::Path;

/// The name of one label and, when its description file gives one, its colour.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelInfo {
    /// What the label stands for, e.g. "grey matter". Never empty.
    pub name: String,
    /// Its colour (ITK-SNAP files give one), 0–255 per component.
    pub rgb: Option<[u8; 3]>,
}

/// The names and colours of a volume's labels, and its background label. A label without an
/// entry has no name (shown by its value) and its palette colour.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct LabelTable {
    entries: BTreeMap<u32, LabelInfo>,
    background: Option<u32>,
}

impl Default for LabelTable {
    /// No names, label [`Self::DEFAULT_BACKGROUND`] background.
    fn default() -> Self {
        Self {
            entries: BTreeMap::new(),
            background: Some(Self::DEFAULT_BACKGROUND),
        }
    }
}

impl LabelTable {
    /// The background label unless told otherwise: 0, as in NIfTI label volumes and ITK-SNAP
    /// ("Clear Label").
    pub const DEFAULT_BACKGROUND: u32 = 0;

    /// Label i named `names[i]`, background 0, no colours.
    pub fn named<S: Into<String>>(names: impl IntoIterator<Item = S>) -> Self {
        let entries = (0u32..)
            .zip(names)
            .map(|(l, n)| {
                (
                    l,
                    LabelInfo {
                        name: n.into(),
                        rgb: None,
                    },
                )
            })
            .collect();
        Self {
            entries,
            ..Self::default()
        }
    }

    /// The labels that have a name (and maybe a colour), by value.
    pub fn entries(&self) -> &BTreeMap<u32, LabelInfo> {
        &self.entries
    }

    /// The name and colour of `label`, if it has an entry.
    pub fn info(&self, label: u32) -> Option<&LabelInfo> {
        self.entries.get(&label)
    }

    /// The name of `label`, if it has one.
    pub fn name(&self, label: u32) -> Option<&str> {
        self.info(label).map(|i| i.name.as_str())
    }

    /// The label drawn transparent as background, or `None` when every label is drawn.
    pub fn background(&self) -> Option<u32> {
        self.background
    }

    /// The same table with these entries instead of its own.
    pub fn with_entries(mut self, entries: BTreeMap<u32, LabelInfo>) -> Self {
        self.entries = entries;
        self
    }

    /// The same table with another background label (`None`: every label is drawn).
    pub fn with_background(mut self, background: Option<u32>) -> Self {
        self.background = background;
        self
    }
}

impl Volume {
    /// Names, colours and background of the labels ([`LabelTable::default`] unless set).
    pub fn label_table(&self) -> &LabelTable {
        &self.label_table
    }

    /// The same volume with this label table.
    pub fn with_label_table(mut self, table: LabelTable) -> Self {
        self.label_table = table;
        self
    }
}

/// Every label present in `labels` with its voxel count, by label value.
pub fn label_counts(labels: &[u32]) -> Vec<(u32, usize)> {
    let mut counts = BTreeMap::new();
    for &l in labels {
        *counts.entry(l).or_insert(0usize) += 1;
    }
    counts.into_iter().collect()
}

/// The largest label description file read: a label a line, far more labels than any atlas.
pub const MAX_LABEL_FILE_BYTES: u64 = 64 << 20;

/// Reads a label description file (JSON or ITK-SNAP text; see the module's docs).
pub fn read_label_names(path: &Path) -> Result<BTreeMap<u32, LabelInfo>, VolumeError> {
    use std::io::Read;
    let format = |message: String| VolumeError::Format {
        path: path.to_path_buf(),
        format: "label description",
        message,
    };
    let mut bytes = Vec::new();
    super::open_regular(path)?
        .take(MAX_LABEL_FILE_BYTES + 1)
        .read_to_end(&mut bytes)
        .map_err(|e| VolumeError::Read {
            path: path.to_path_buf(),
            message: e.to_string(),
        })?;
    if bytes.len() as u64 > MAX_LABEL_FILE_BYTES {
        return Err(format(format!(
            "it is larger than {} MiB",
            MAX_LABEL_FILE_BYTES >> 20
        )));
    }
    let text = String::from_utf8(bytes).map_err(|e| {
        format(format!(
            "it is not UTF-8 text (byte {})",
            e.utf8_error().valid_up_to()
        ))
    })?;
    parse_label_names(&text).map_err(format)
}

/// Parses the text of a label description file (JSON or ITK-SNAP; see the module's docs).
/// The error names the line (or JSON key) and what is wrong with it.
pub fn parse_label_names(text: &str) -> Result<BTreeMap<u32, LabelInfo>, String> {
    let text = text.strip_prefix('\u{feff}').unwrap_or(text);
    let entries = if text.trim_start().starts_with(['{', '[']) {
        parse_json(text)?
    } else {
        parse_itk_snap(text)?
    };
    if entries.is_empty() {
        return Err("it names no labels".into());
    }
    Ok(entries)
}

/// A JSON object's entries in file order (duplicate keys kept, so that they can be refused),
/// or a list's entries keyed by their index.
struct JsonNames(Vec<(String, Option<String>)>);

impl<'de> serde::Deserialize<'de> for JsonNames {
    fn deserialize<D: serde::Deserializer<'de>>(d: D) -> Result<Self, D::Error> {
        struct Entries;
        impl<'de> serde::de::Visitor<'de> for Entries {
            type Value = JsonNames;
            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str(r#"an object {"1": "name", …} or a list of names"#)
            }
            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut m: A,
            ) -> Result<JsonNames, A::Error> {
                let mut out = Vec::new();
                while let Some((k, v)) = m.next_entry::<String, String>()? {
                    out.push((k, Some(v)));
                }
                Ok(JsonNames(out))
            }
            fn visit_seq<A: serde::de::SeqAccess<'de>>(
                self,
                mut s: A,
            ) -> Result<JsonNames, A::Error> {
                let mut out = Vec::new();
                while let Some(v) = s.next_element::<Option<String>>()? {
                    out.push((out.len().to_string(), v));
                }
                Ok(JsonNames(out))
            }
        }
        d.deserialize_any(Entries)
    }
}

fn parse_json(text: &str) -> Result<BTreeMap<u32, LabelInfo>, String> {
    let JsonNames(raw) = serde_json::from_str(text).map_err(|e| format!("JSON: {e}"))?;
    let mut entries = BTreeMap::new();
    for (key, name) in raw {
        let Some(name) = name else { continue };
        let label = parse_label(&key).map_err(|why| format!("key {key:?}: {why}"))?;
        let name = check_name(&name).map_err(|why| format!("key {key:?}: {why}"))?;
        if entries
            .insert(label, LabelInfo { name, rgb: None })
            .is_some()
        {
            return Err(format!("key {key:?}: label {label} is named twice"));
        }
    }
    Ok(entries)
}

fn parse_itk_snap(text: &str) -> Result<BTreeMap<u32, LabelInfo>, String> {
    let mut entries = BTreeMap::new();
    let mut first_line = BTreeMap::new();
    for (i, line) in text.lines().enumerate() {
        let n = i + 1;
        let Some((label, info)) = parse_itk_line(line).map_err(|why| format!("line {n}: {why}"))?
        else {
            continue;
        };
        if let Some(before) = first_line.insert(label, n) {
            return Err(format!(
                "line {n}: label {label} is already described on line {before}"
            ));
        }
        entries.insert(label, info);
    }
    Ok(entries)
}

/// One line of an ITK-SNAP label description: `None` for a blank or `#` line.
fn parse_itk_line(line: &str) -> Result<Option<(u32, LabelInfo)>, String> {
    const SHAPE: &str = r#"IDX -R- -G- -B- -A-- VIS MSH "LABEL""#;
    let line = line.trim();
    if line.is_empty() || line.starts_with('#') {
        return Ok(None);
    }
    let Some(open) = line.find('"') else {
        return Err(format!("no quoted label name; expected {SHAPE}"));
    };
    let close = line.rfind('"').expect("a quote was found");
    if close == open {
        return Err("the label name has no closing quote".into());
    }
    let after = line[close + 1..].trim();
    if !(after.is_empty() || after.starts_with('#')) {
        return Err(format!("unexpected text {after:?} after the label name"));
    }
    let fields: Vec<&str> = line[..open].split_whitespace().collect();
    let [idx, r, g, b, a, vis, msh] = fields[..] else {
        return Err(format!(
            "{} fields before the label name; expected 7 ({SHAPE})",
            fields.len()
        ));
    };
    let label = parse_label(idx).map_err(|why| format!("IDX {idx:?}: {why}"))?;
    let component = |what: &str, s: &str| match whole(s).and_then(|v| u8::try_from(v).ok()) {
        Some(v) => Ok(v),
        None => Err(format!(
            "{what} {s:?} is not a colour component (a whole number from 0 to 255)"
        )),
    };
    let rgb = [
        component("-R-", r)?,
        component("-G-", g)?,
        component("-B-", b)?,
    ];
    if !a
        .parse::<f64>()
        .is_ok_and(|v| v.is_finite() && (0.0..=1.0).contains(&v))
    {
        return Err(format!(
            "-A-- {a:?} is not an opacity (a number from 0 to 1)"
        ));
    }
    for (what, s) in [("VIS", vis), ("MSH", msh)] {
        if s != "0" && s != "1" {
            return Err(format!("{what} {s:?} is neither 0 nor 1"));
        }
    }
    let name = check_name(&line[open + 1..close])?;
    Ok(Some((
        label,
        LabelInfo {
            name,
            rgb: Some(rgb),
        },
    )))
}

/// A string of ASCII digits as a number (no sign, no spaces), or `None`.
fn whole(s: &str) -> Option<u64> {
    if s.is_empty() || !s.bytes().all(|b| b.is_ascii_digit()) {
        return None;
    }
    // More digits than a u64 holds fail to parse: not a label either.
    s.parse::<u64>().ok()
}

/// A label value: a whole number from 0 to [`MAX_LABEL`].
fn parse_label(s: &str) -> Result<u32, String> {
    match whole(s) {
        Some(v) if v <= MAX_LABEL as u64 => Ok(v as u32),
        _ => Err(format!(
            "not a label (a whole number from 0 to {MAX_LABEL})"
        )),
    }
}

/// A label name, trimmed; empty names are refused.
fn check_name(name: &str) -> Result<String, String> {
    let name = name.trim();
    if name.is_empty() {
        return Err("the label name is empty".into());
    }
    Ok(name.to_string())
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    const ITK: &str = r#"################################################
# ITK-SnAP Label Description File
# IDX   -R-  -G-  -B-  -A--  VIS MSH  LABEL
################################################
    0     0    0    0        0  0  0    "Clear Label"
    1   255    0    0        1  1  1    "grey matter"
    2     0  255    0     0.75  1  0    "white matter"   # a comment
  300	0	0	255	1	0	1	"CSF, ventricles"
2147483647 1 2 3 1 1 1 "the largest"
"#;

    #[test]
    fn reads_itk_snap_label_descriptions() {
        let t = parse_label_names(ITK).unwrap();
        assert_eq!(t.len(), 5);
        assert_eq!(t[&0].name, "Clear Label");
        assert_eq!(t[&1].rgb, Some([255, 0, 0]));
        assert_eq!(t[&2].name, "white matter");
        assert_eq!(t[&300].name, "CSF, ventricles");
        assert_eq!(t[&300].rgb, Some([0, 0, 255]));
        assert_eq!(t[&MAX_LABEL].rgb, Some([1, 2, 3]));
        // CRLF line ends and a byte order mark change nothing.
        let crlf = format!("\u{feff}{}", ITK.replace('\n', "\r\n"));
        assert_eq!(parse_label_names(&crlf).unwrap(), t);
    }

    #[test]
    fn reads_json_objects_and_lists() {
        let t =
            parse_label_names(r#" {"1": "grey matter", "0007": " vessel ", "0": "bg"}"#).unwrap();
        assert_eq!(t[&1].name, "grey matter");
        assert_eq!(t[&7].name, "vessel");
        assert!(t.values().all(|i| i.rgb.is_none()));
        let l = parse_label_names(r#"["background", null, "b"]"#).unwrap();
        assert_eq!(l.keys().copied().collect::<Vec<_>>(), [0, 2]);
        assert_eq!(l[&2].name, "b");
    }

    #[test]
    fn malformed_files_are_refused_with_their_line_or_key() {
        let line5 = |l: &str| format!("# a\n\n1 1 1 1 1 1 1 \"a\"\n# b\n{l}\n");
        for (text, needle) in [
            (line5(r#"2 0 0 0 1 1 "x""#), "line 5: 6 fields"),
            (line5(r#"2 0 0 0 1 1 1 1 "x""#), "line 5: 8 fields"),
            (line5("2 0 0 0 1 1 1 x"), "line 5: no quoted label name"),
            (
                line5(r#"2 0 0 0 1 1 1 "x"#),
                "line 5: the label name has no closing",
            ),
            (
                line5(r#"2 0 0 0 1 1 1 "x" y"#),
                "line 5: unexpected text \"y\"",
            ),
            (line5(r#"2 256 0 0 1 1 1 "x""#), "line 5: -R- \"256\""),
            (line5(r#"2 0 -1 0 1 1 1 "x""#), "line 5: -G- \"-1\""),
            (line5(r#"2 0 0 1.5 1 1 1 "x""#), "line 5: -B- \"1.5\""),
            (line5(r#"2 0 0 0 1.1 1 1 "x""#), "line 5: -A-- \"1.1\""),
            (line5(r#"2 0 0 0 nan 1 1 "x""#), "line 5: -A-- \"nan\""),
            (line5(r#"2 0 0 0 1 2 1 "x""#), "line 5: VIS \"2\""),
            (line5(r#"2 0 0 0 1 1 x "x""#), "line 5: MSH \"x\""),
            (line5(r#"-2 0 0 0 1 1 1 "x""#), "line 5: IDX \"-2\""),
            (line5(r#"+2 0 0 0 1 1 1 "x""#), "line 5: IDX \"+2\""),
            (line5(r#"2147483648 0 0 0 1 1 1 "x""#), "line 5: IDX"),
            (
                line5(r#"99999999999999999999999 0 0 0 1 1 1 "x""#),
                "line 5: IDX",
            ),
            (
                line5(r#"2 0 0 0 1 1 1 "  ""#),
                "line 5: the label name is empty",
            ),
            (
                line5(r#"1 0 0 0 1 1 1 "again""#),
                "line 5: label 1 is already described on line 3",
            ),
            ("# only comments\n\n".into(), "names no labels"),
            ("".into(), "names no labels"),
            (r#"{"1": "a", "01": "b"}"#.into(), "label 1 is named twice"),
            (r#"{"x": "a"}"#.into(), "key \"x\": not a label"),
            (r#"{"-1": "a"}"#.into(), "key \"-1\""),
            (r#"{"4294967296": "a"}"#.into(), "not a label"),
            (r#"{"1": ""}"#.into(), "empty"),
            (r#"{"1": 5}"#.into(), "JSON"),
            (r#"{"1": "a""#.into(), "JSON"),
            (r#"[1, 2]"#.into(), "JSON"),
            ("{}".into(), "names no labels"),
            ("[null]".into(), "names no labels"),
        ] {
            let err = parse_label_names(&text).expect_err(&text);
            assert!(err.contains(needle), "{text:?}: {err:?} lacks {needle:?}");
        }
        // JSON syntax errors name their line.
        let err = parse_label_names("{\n\"1\": \"a\",\n\"2\" \"b\"}").unwrap_err();
        assert!(err.contains("line 3"), "{err}");
    }

    #[test]
    fn reading_refuses_what_is_not_a_small_text_file() {
        let dir = std::env::temp_dir().join(format!("hsne-label-names-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let bad = dir.join("latin1.txt");
        std::fs::write(&bad, b"1 0 0 0 1 1 1 \"gr\xfcn\"\n").unwrap();
        let err = read_label_names(&bad).unwrap_err().to_string();
        assert!(
            err.contains("not UTF-8") && err.contains("latin1.txt"),
            "{err}"
        );
        let good = dir.join("names.json");
        std::fs::write(&good, r#"{"3": "three"}"#).unwrap();
        assert_eq!(read_label_names(&good).unwrap()[&3].name, "three");
        assert!(read_label_names(&dir).is_err(), "a folder");
        assert!(read_label_names(&dir.join("missing")).is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn counts_and_tables() {
        assert_eq!(
            label_counts(&[5, 0, 5, MAX_LABEL, 0, 5]),
            [(0, 2), (5, 3), (MAX_LABEL, 1)]
        );
        assert!(label_counts(&[]).is_empty());
        let t = LabelTable::named(["bg", "a"]);
        assert_eq!(
            (t.name(1), t.name(2), t.background()),
            (Some("a"), None, Some(0))
        );
        assert_eq!(t.clone().with_background(None).background(), None);
        assert_eq!(
            LabelTable::default().background(),
            Some(LabelTable::DEFAULT_BACKGROUND)
        );
    }

    fn itk_line(label: u32, info: &LabelInfo, a: &str, vis: u8, msh: u8) -> String {
        let [r, g, b] = info.rgb.unwrap();
        format!("{label} {r} {g} {b} {a} {vis} {msh} \"{}\"", info.name)
    }

    fn label_info() -> impl Strategy<Value = LabelInfo> {
        ("[a-zA-Z0-9 ,'()#-]{0,12}[a-zA-Z0-9]", any::<[u8; 3]>()).prop_map(|(name, rgb)| {
            LabelInfo {
                name,
                rgb: Some(rgb),
            }
        })
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        /// Any text: an answer, never a panic; what is accepted is valid.
        #[test]
        fn any_text_is_parsed_or_refused(text in r#"[ \t\n#"0-9a-z.,\-+\[\]{}:\r]{0,200}"#) {
            if let Ok(t) = parse_label_names(&text) {
                prop_assert!(!t.is_empty());
                for (&l, info) in &t {
                    prop_assert!(l <= MAX_LABEL);
                    prop_assert!(!info.name.is_empty() && info.name.trim() == info.name);
                }
            }
        }

        /// Written tables read back as they were, in either format.
        #[test]
        fn tables_round_trip(
            table in proptest::collection::btree_map(0..=MAX_LABEL, label_info(), 1..20),
            a in prop_oneof![Just("0"), Just("1"), Just("0.5"), Just("1.000")],
            vis in 0u8..2,
        ) {
            let text: String = table
                .iter()
                .map(|(&l, i)| itk_line(l, i, a, vis, 1 - vis) + "\n")
                .collect();
            let want: BTreeMap<u32, LabelInfo> = table
                .iter()
                .map(|(&l, i)| (l, LabelInfo { name: i.name.trim().to_string(), rgb: i.rgb }))
                .collect();
            prop_assert_eq!(parse_label_names(&text).unwrap(), want.clone());
            let json = serde_json::to_string(
                &table.iter().map(|(l, i)| (l.to_string(), &i.name)).collect::<BTreeMap<_, _>>(),
            ).unwrap();
            let names: Vec<_> = parse_label_names(&json).unwrap().into_iter()
                .map(|(l, i)| (l, i.name)).collect();
            let want_names: Vec<_> = want.into_iter().map(|(l, i)| (l, i.name)).collect();
            prop_assert_eq!(names, want_names);
        }

        /// A valid file with one field replaced: accepted or refused naming that line.
        #[test]
        fn a_damaged_field_is_refused_on_its_line(
            table in proptest::collection::btree_map(0..1000u32, label_info(), 2..10),
            line in 0usize..10,
            field in 0usize..8,
            token in r#"[-+0-9a-z.\x22]{0,6}"#,
        ) {
            let mut lines: Vec<String> = table.iter().map(|(&l, i)| itk_line(l, i, "1", 1, 1)).collect();
            let line = line % lines.len();
            let mut fields: Vec<String> = lines[line].splitn(8, ' ').map(String::from).collect();
            fields[field] = token;
            lines[line] = fields.join(" ");
            if let Err(e) = parse_label_names(&lines.join("\n")) {
                // A changed IDX may repeat a later line's label: refused on that line.
                let n = line + 1;
                prop_assert!(
                    e.starts_with(&format!("line {n}: "))
                        || e.ends_with(&format!("already described on line {n}")),
                    "{}", e
                );
            }
        }
    }
}

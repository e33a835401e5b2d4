//! Reading a TOML scene without the toml crate's spanned tree (issue 17: a scene of 1,000
//! `[[volumes]]` spent 63% of its per-instance load in `toml::Deserializer::parse`).
//!
//! The text goes through the toml crate's own lexer and parser (`toml_parser`), so the
//! tokens, events and syntax checks are the toml crate's; the two checks that
//! `toml::de::DeTable::parse` adds around the parser are made here too, in the receiver
//! (one dynamic call per event instead of three): comments and newlines are validated by
//! toml_parser's decoder as `ValidateWhitespace` does, and nesting deeper than
//! `RecursionGuard`'s limit is refused. The events are assembled in a flat tree by
//! the toml crate's rules for tables (`toml/src/de/parser/{document,inline_table}.rs`:
//! duplicate keys, tables defined twice, dotted keys, `[a.b]` before `[a]`, arrays of
//! tables), and the raw schema is deserialised from that tree through serde, with the same
//! visitor calls as the toml crate's deserializer (integers as i64, then u64, i128, u128;
//! floats parsed from the same decoded text; strings borrowed where the text has no escape).
//!
//! This reader only ever answers for a document it accepts: any problem (a syntax error, a
//! duplicate key, a datetime, a value the schema refuses, a table of more than
//! [`MAX_TABLE_ENTRIES`] keys) gives `None`, and the caller reads the text again through the
//! toml crate, whose error is the one reported. So the errors are the toml crate's by
//! construction; what this module must get right is that a document it accepts is accepted
//! by the toml crate with the same meaning, which `tests/tests/scene_toml_reader.rs` checks
//! for every scene in the repository and for documents that exercise each rule.

use std::borrow::Cow;
use std::fmt;

use serde::de::value::CowStrDeserializer;
use serde::de::{self, DeserializeSeed, Deserializer, IntoDeserializer, MapAccess, SeqAccess, Visitor};
use toml_parser::decoder::{Encoding, ScalarKind};
use toml_parser::parser::EventReceiver;
use toml_parser::{ErrorSink, ParseError, Raw, Source, Span};

/// The toml crate's nesting limit (`toml::de::parser::LIMIT`, not public): arrays and inline
/// tables nest at most this deep, and a dotted key has fewer parts.
const NESTING_LIMIT: u32 = 80;

/// A table with more keys is left to the toml crate: no table of the scene schema has more
/// than 20 keys (so such a table is refused there), and the linear key search here stays
/// cheap on hostile input.
pub(crate) const MAX_TABLE_ENTRIES: usize = 64;

/// Deserialises `T` from TOML `text`, or `None` for any problem (see the module docs).
#[cfg(test)]
pub(crate) fn from_str<'i, T: de::Deserialize<'i>>(text: &'i str) -> Option<T> {
    from_str_with_volumes(text, &mut |_| {})
}

/// What a `[[volumes]]` table of the document names, as soon as the table is complete
/// (when a header outside it follows, or at the end of the document): its `file` and
/// `density_grid` where they are strings. Only a hint, given before the document is known
/// to be valid: the scene may still be refused.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) struct VolumeHint<'a> {
    /// `file`, as written (decoded).
    pub file: &'a str,
    /// `density_grid`, if the table has one.
    pub density_grid: Option<&'a str>,
}

/// [`from_str`], calling `volume` with the [`VolumeHint`] of each `[[volumes]]` table that
/// has a string `file`, a string or no `density_grid` and no `shader`, in document order,
/// while the rest of the document is still being read (issue 17: the build's grids can be
/// decoded meanwhile).
///
/// The whole document is lexed before it is parsed (~1 ms for 1,000 volumes), so the first
/// `[[volumes]]` table is hinted sooner by reading [`first_volume_prefix`] alone first: that
/// table may be hinted twice, and a hint from the prefix is right only when the prefix
/// ends where the table does (a cut inside a multi-line value makes the prefix a
/// different document, or none).
pub(crate) fn from_str_with_volumes<'i, T: de::Deserialize<'i>>(text: &'i str, volume: &mut dyn FnMut(VolumeHint<'_>)) -> Option<T> {
    if let Some(prefix) = first_volume_prefix(text) {
        let _ = Tree::parse(prefix, volume);
    }
    let mut nodes = Tree::parse(text, volume)?;
    T::deserialize(Value {
        nodes: &mut nodes,
        id: ROOT,
    })
    .ok()
}

/// [`first_volume_prefix`] is read ahead only up to this many bytes.
const MAX_PREFIX: usize = 64 << 10;

/// The text up to the end of the first `[[volumes]]` table: to the first line after its
/// header that starts with `[` but not `[volumes.` (another header, if that line is not
/// inside a multi-line value). `None` without such a line, or when the prefix is longer
/// than [`MAX_PREFIX`] or than half the text (then reading it twice would cost more than
/// it saves).
fn first_volume_prefix(text: &str) -> Option<&str> {
    const HEADER: &str = "[[volumes]]";
    let start = if text.starts_with(HEADER) {
        0
    } else {
        text.find("\n[[volumes]]")? + 1
    };
    let mut end = start + HEADER.len();
    loop {
        end += text.get(end..MAX_PREFIX.min(text.len()))?.find("\n[")? + 1;
        if !text.get(end..)?.starts_with("[volumes.") {
            break;
        }
    }
    (end <= text.len() / 2).then(|| text.get(..end)).flatten()
}

type Id = usize;

/// The document's root table.
const ROOT: Id = 0;

/// A node of the document, as the toml crate's `DeValue` holds it.
enum Node<'i> {
    /// Decoded text (borrowed from the document when it has no escape).
    String(Cow<'i, str>),
    /// Decoded digits and their radix, converted when deserialised (as `DeInteger`).
    Integer(Cow<'i, str>, u32),
    /// Decoded text of a float, parsed when deserialised (as `DeFloat`).
    Float(Cow<'i, str>),
    Boolean(bool),
    Array(Array),
    Table(Table<'i>),
    /// Moved out by the deserialiser.
    Taken,
}

struct Array {
    items: Vec<Id>,
    /// Made by `[[name]]` headers (only those can take another one).
    of_tables: bool,
}

/// A table and the flags of the toml crate's `DeTable`.
#[derive(Default)]
struct Table<'i> {
    entries: Vec<(Cow<'i, str>, Id)>,
    /// Created on the way to a deeper key (`[a.b]` or `a.b = 1` creates `a`).
    implicit: bool,
    /// Created or extended by a dotted key.
    dotted: bool,
    /// An inline table `{ .. }` or a table inside one.
    inline: bool,
}

impl<'i> Table<'i> {
    fn get(&self, key: &str) -> Option<Id> {
        self.entries.iter().find(|(name, _)| name == key).map(|&(_, id)| id)
    }
}

/// An array or inline table whose values are being read.
enum Open<'i> {
    /// The array, and where its items start in [`Tree::items`].
    Array(Id, usize),
    /// The inline table, and the key of the pair whose value is being read.
    Inline(Id, Option<Vec<Cow<'i, str>>>),
}

/// Records that the toml parser or decoder reported a problem (which one does not matter:
/// the toml crate's pass reports it).
#[derive(Default)]
struct Problem(bool);

impl ErrorSink for Problem {
    fn report_error(&mut self, _error: ParseError) {
        self.0 = true;
    }
}

struct Tree<'i, 'h> {
    source: Source<'i>,
    nodes: Vec<Node<'i>>,
    /// The table that the document's key/value pairs go to: the root or the last header's.
    table: Id,
    /// The parts of the key being read (a header's or a pair's).
    keys: Vec<Cow<'i, str>>,
    /// The key of the document-level pair whose value is being read.
    pending: Option<Vec<Cow<'i, str>>>,
    /// The arrays and inline tables being read, innermost last.
    open: Vec<Open<'i>>,
    /// The items of the open arrays, innermost last (each array is sized once when closed).
    items: Vec<Id>,
    /// Open arrays and inline tables, and the parts of the current key, as
    /// `RecursionGuard` counts them.
    depth: u32,
    key_depth: u32,
    /// A rule of the toml crate was broken, or the document is not one this reader takes.
    failed: bool,
    /// The last `[[volumes]]` table, until a header outside it (see [`VolumeHint`]).
    volume: Option<Id>,
    /// Told of each complete `[[volumes]]` table.
    on_volume: &'h mut dyn FnMut(VolumeHint<'_>),
}

impl<'i, 'h> Tree<'i, 'h> {
    /// The document's nodes (the root table first), or `None` for any problem.
    fn parse(text: &'i str, on_volume: &'h mut dyn FnMut(VolumeHint<'_>)) -> Option<Vec<Node<'i>>> {
        let source = Source::new(text);
        let tokens = source.lex().into_vec();
        let mut tree = Tree {
            source,
            nodes: Vec::with_capacity(tokens.len() / 2 + 1),
            table: ROOT,
            keys: Vec::new(),
            pending: None,
            open: Vec::new(),
            items: Vec::new(),
            depth: 0,
            key_depth: 0,
            failed: false,
            volume: None,
            on_volume,
        };
        tree.nodes.push(Node::Table(Table::default()));
        let mut problem = Problem::default();
        // As `toml::de::parser::parse_document`, with its two wrapping receivers folded in.
        toml_parser::parser::parse_document(&tokens, &mut tree, &mut problem);
        let complete = tree.keys.is_empty() && tree.pending.is_none() && tree.open.is_empty();
        let accepted = !problem.0 && !tree.failed && complete;
        if accepted {
            tree.finish_volume();
        }
        accepted.then_some(tree.nodes)
    }

    /// Tells `on_volume` of the last `[[volumes]]` table, if any (see [`VolumeHint`]).
    fn finish_volume(&mut self) {
        let Some(Node::Table(table)) = self.volume.take().map(|id| &self.nodes[id]) else {
            return;
        };
        let string = |key: &str| match table.get(key).map(|id| &self.nodes[id]) {
            None => Ok(None),
            Some(Node::String(text)) => Ok(Some(&**text)),
            Some(_) => Err(()),
        };
        if let (Ok(Some(file)), Ok(density_grid), None) = (string("file"), string("density_grid"), table.get("shader")) {
            (self.on_volume)(VolumeHint { file, density_grid });
        }
    }

    fn table_mut(&mut self, id: Id) -> Option<&mut Table<'i>> {
        match &mut self.nodes[id] {
            Node::Table(table) => Some(table),
            _ => None,
        }
    }

    fn push(&mut self, node: Node<'i>) -> Id {
        self.nodes.push(node);
        self.nodes.len() - 1
    }

    /// Adds `key = value` to table `table` (a new key: checked by the caller).
    fn insert(&mut self, table: Id, key: Cow<'i, str>, value: Id) -> Option<()> {
        let table = self.table_mut(table)?;
        if table.entries.len() >= MAX_TABLE_ENTRIES {
            return None;
        }
        table.entries.push((key, value));
        Some(())
    }

    /// Splits a key into its last part and the path to it; `None` for no key or a path the
    /// toml crate refuses as too deep.
    fn split_key(mut keys: Vec<Cow<'i, str>>) -> Option<(Vec<Cow<'i, str>>, Cow<'i, str>)> {
        let key = keys.pop()?;
        (keys.len() < NESTING_LIMIT as usize).then_some((keys, key))
    }

    fn decode_key(&self, span: Span, encoding: Option<Encoding>, error: &mut dyn ErrorSink) -> Option<Cow<'i, str>> {
        let text = self.source.input().get(span.start()..span.end())?;
        // A bare key (`A-Za-z0-9_-`) is its own decoded text.
        if encoding.is_none()
            && !text.is_empty()
            && text
                .bytes()
                .all(|byte| byte.is_ascii_alphanumeric() || byte == b'_' || byte == b'-')
        {
            return Some(Cow::Borrowed(text));
        }
        let raw = Raw::new_unchecked(text, encoding, span);
        let mut decoded = Cow::Borrowed("");
        raw.decode_key(&mut decoded, error);
        Some(decoded)
    }

    /// The document's `descend_path`: the table at `path` from `table`, creating implicit
    /// tables on the way; through an array of tables, its last table.
    fn descend(&mut self, mut table: Id, path: &[Cow<'i, str>], dotted: bool) -> Option<Id> {
        for key in path {
            let existing = self.table_mut(table)?.get(key);
            table = match existing {
                None => {
                    let child = self.push(Node::Table(Table {
                        implicit: true,
                        dotted,
                        ..Table::default()
                    }));
                    self.insert(table, key.clone(), child)?;
                    child
                }
                Some(child) => match &mut self.nodes[child] {
                    Node::Array(array) if array.of_tables => {
                        let last = *array.items.last()?;
                        self.table_mut(last)?;
                        last
                    }
                    Node::Table(found) => {
                        if found.inline {
                            return None;
                        }
                        if dotted && found.implicit {
                            found.dotted = true;
                        }
                        if dotted && !found.implicit {
                            return None;
                        }
                        child
                    }
                    _ => return None,
                },
            };
        }
        Some(table)
    }

    /// The inline table's `descend_path` (no arrays of tables inside an inline table).
    fn descend_inline(&mut self, mut table: Id, path: &[Cow<'i, str>]) -> Option<Id> {
        for key in path {
            let existing = self.table_mut(table)?.get(key);
            table = match existing {
                None => {
                    let child = self.push(Node::Table(Table {
                        implicit: true,
                        dotted: true,
                        inline: true,
                        ..Table::default()
                    }));
                    self.insert(table, key.clone(), child)?;
                    child
                }
                Some(child) => match &self.nodes[child] {
                    Node::Table(found) if found.implicit => child,
                    _ => return None,
                },
            };
        }
        Some(table)
    }

    /// A table header `[a.b]` or `[[a.b]]`: the toml crate's `finish_table` and
    /// `start_table`, with the header's table put in place at once (the pairs below a header
    /// cannot reach any other table, so the order is the same).
    fn header(&mut self, is_array: bool) -> Option<()> {
        let (path, key) = Self::split_key(std::mem::take(&mut self.keys))?;
        // `[volumes.shader]` and the like still add to the last `[[volumes]]` table.
        let volumes = path.first().unwrap_or(&key) == "volumes";
        if !volumes || path.is_empty() {
            self.finish_volume();
        }
        let volume_element = is_array && volumes && path.is_empty();
        let parent = self.descend(ROOT, &path, false)?;
        let existing = self.table_mut(parent)?.get(&key);
        let table = if is_array {
            let table = self.push(Node::Table(Table::default()));
            match existing {
                None => {
                    let array = self.push(Node::Array(Array {
                        items: vec![table],
                        of_tables: true,
                    }));
                    self.insert(parent, key, array)?;
                }
                Some(existing) => match &mut self.nodes[existing] {
                    Node::Array(array) if array.of_tables => array.items.push(table),
                    _ => return None,
                },
            }
            if volume_element {
                self.volume = Some(table);
            }
            table
        } else {
            match existing {
                None => {
                    let table = self.push(Node::Table(Table::default()));
                    self.insert(parent, key, table)?;
                    table
                }
                // A table only created on the way to a deeper header: now defined.
                Some(existing) => match &mut self.nodes[existing] {
                    Node::Table(found) if found.implicit && !found.dotted => {
                        found.implicit = false;
                        found.dotted = false;
                        existing
                    }
                    _ => return None,
                },
            }
        };
        self.table = table;
        Some(())
    }

    /// A document-level `key = value` (`capture_key_value`).
    fn document_pair(&mut self, keys: Vec<Cow<'i, str>>, value: Id) -> Option<()> {
        let (path, key) = Self::split_key(keys)?;
        let dotted = !path.is_empty();
        let parent = self.descend(self.table, &path, dotted)?;
        let table = self.table_mut(parent)?;
        if (dotted && !table.implicit) || table.get(&key).is_some() {
            return None;
        }
        self.insert(parent, key, value)
    }

    /// A `key = value` of an inline table (`inline_table::State::finish_value`).
    fn inline_pair(&mut self, inline: Id, keys: Vec<Cow<'i, str>>, value: Id) -> Option<()> {
        let (path, key) = Self::split_key(keys)?;
        let parent = self.descend_inline(inline, &path)?;
        let table = self.table_mut(parent)?;
        if table.dotted == path.is_empty() || table.get(&key).is_some() {
            return None;
        }
        self.insert(parent, key, value)
    }

    /// A value (scalar, array or inline table) has been read.
    fn value(&mut self, value: Id) -> Option<()> {
        match self.open.last_mut() {
            Some(Open::Array(..)) => {
                self.items.push(value);
                Some(())
            }
            Some(Open::Inline(inline, keys)) => {
                let (inline, keys) = (*inline, keys.take()?);
                self.inline_pair(inline, keys, value)
            }
            None => {
                let keys = self.pending.take()?;
                self.document_pair(keys, value)
            }
        }
    }

    fn scalar(&mut self, span: Span, encoding: Option<Encoding>, error: &mut dyn ErrorSink) -> Option<()> {
        let text = self.source.input().get(span.start()..span.end())?;
        let plain = if encoding.is_none() { plain_number(text) } else { None };
        let node = match plain {
            Some(true) => Node::Float(Cow::Borrowed(text)),
            Some(false) => Node::Integer(Cow::Borrowed(text), 10),
            None => Self::decode_scalar(Raw::new_unchecked(text, encoding, span), error)?,
        };
        let id = self.push(node);
        self.value(id)
    }

    /// A scalar as toml_parser's decoder reads it.
    fn decode_scalar(raw: Raw<'i>, error: &mut dyn ErrorSink) -> Option<Node<'i>> {
        let mut decoded = Cow::Borrowed("");
        Some(match raw.decode_scalar(&mut decoded, error) {
            ScalarKind::String => Node::String(decoded),
            ScalarKind::Boolean(value) => Node::Boolean(value),
            ScalarKind::Float => Node::Float(decoded),
            ScalarKind::Integer(radix) => Node::Integer(decoded, radix.value()),
            // No scene key takes a datetime: left to the toml crate to refuse.
            ScalarKind::DateTime => return None,
        })
    }

    fn close(&mut self, inline: bool) -> Option<()> {
        let id = match self.open.pop()? {
            Open::Array(id, start) if !inline => {
                let items = self.items.split_off(start.min(self.items.len()));
                match &mut self.nodes[id] {
                    Node::Array(array) => array.items = items,
                    _ => return None,
                }
                id
            }
            Open::Inline(id, None) if inline => id,
            _ => return None,
        };
        self.value(id)
    }

    fn check(&mut self, step: Option<()>) {
        if step.is_none() {
            self.failed = true;
        }
    }

    /// `RecursionGuard`: an array or inline table opened; refused past the limit.
    fn nest(&mut self) {
        self.depth += 1;
        if self.depth > NESTING_LIMIT {
            self.failed = true;
        }
    }

    fn unnest(&mut self) {
        self.depth = self.depth.saturating_sub(1);
    }
}

impl EventReceiver for Tree<'_, '_> {
    fn std_table_open(&mut self, _span: Span, _error: &mut dyn ErrorSink) {
        let clean = self.open.is_empty() && self.pending.is_none() && self.keys.is_empty();
        self.check(clean.then_some(()));
    }
    fn std_table_close(&mut self, _span: Span, _error: &mut dyn ErrorSink) {
        self.key_depth = 0;
        let step = self.header(false);
        self.check(step);
    }
    fn array_table_open(&mut self, span: Span, error: &mut dyn ErrorSink) {
        self.std_table_open(span, error);
    }
    fn array_table_close(&mut self, _span: Span, _error: &mut dyn ErrorSink) {
        self.key_depth = 0;
        let step = self.header(true);
        self.check(step);
    }
    fn inline_table_open(&mut self, _span: Span, _error: &mut dyn ErrorSink) -> bool {
        let id = self.push(Node::Table(Table {
            inline: true,
            ..Table::default()
        }));
        self.open.push(Open::Inline(id, None));
        self.nest();
        true
    }
    fn inline_table_close(&mut self, _span: Span, _error: &mut dyn ErrorSink) {
        self.unnest();
        let step = self.close(true);
        self.check(step);
    }
    fn array_open(&mut self, _span: Span, _error: &mut dyn ErrorSink) -> bool {
        let id = self.push(Node::Array(Array {
            items: Vec::new(),
            of_tables: false,
        }));
        self.open.push(Open::Array(id, self.items.len()));
        self.nest();
        true
    }
    fn array_close(&mut self, _span: Span, _error: &mut dyn ErrorSink) {
        self.unnest();
        let step = self.close(false);
        self.check(step);
    }
    fn simple_key(&mut self, span: Span, encoding: Option<Encoding>, error: &mut dyn ErrorSink) {
        // `RecursionGuard` refuses a key of more than `NESTING_LIMIT + 1` parts.
        self.key_depth = self.key_depth.saturating_add(1);
        if self.key_depth > NESTING_LIMIT + 1 {
            self.failed = true;
            return;
        }
        match self.decode_key(span, encoding, error) {
            Some(key) => self.keys.push(key),
            None => self.failed = true,
        }
    }
    fn key_val_sep(&mut self, _span: Span, _error: &mut dyn ErrorSink) {
        self.key_depth = 0;
        let keys = std::mem::take(&mut self.keys);
        let step = match self.open.last_mut() {
            None if self.pending.is_none() => {
                self.pending = Some(keys);
                Some(())
            }
            Some(Open::Inline(_, slot @ None)) => {
                *slot = Some(keys);
                Some(())
            }
            _ => None,
        };
        self.check(step);
    }
    fn scalar(&mut self, span: Span, encoding: Option<Encoding>, error: &mut dyn ErrorSink) {
        let step = Tree::scalar(self, span, encoding, error);
        self.check(step);
    }
    fn comment(&mut self, span: Span, error: &mut dyn ErrorSink) {
        // `ValidateWhitespace`: control characters in a comment are refused.
        match self.source.input().get(span.start()..span.end()) {
            Some(text) => Raw::new_unchecked(text, None, span).decode_comment(error),
            None => self.failed = true,
        }
    }
    fn newline(&mut self, span: Span, error: &mut dyn ErrorSink) {
        // `ValidateWhitespace`: a lone carriage return is refused.
        match self.source.input().get(span.start()..span.end()) {
            Some(text) => Raw::new_unchecked(text, None, span).decode_newline(error),
            None => self.failed = true,
        }
    }
    fn error(&mut self, _span: Span, _error: &mut dyn ErrorSink) {
        self.failed = true;
    }
}

/// Whether `text` is a decimal float (`Some(true)`) or integer (`Some(false)`) written
/// without underscores, such as `-12`, `0.5` or `6.02e+23`: TOML's `dec-int` and `float`
/// (`float-int-part ( exp / frac [ exp ] )`) without `_`, whose decoded text is the text
/// itself. These are most of a scene's scalars (16 numbers per instance matrix), and
/// toml_parser's decoder spends ~800 instructions on each (it first tries a datetime).
/// `None` for everything else (underscores, `0x..`, `inf`, `nan`, datetimes, leading zeros,
/// malformed numbers), which toml_parser's decoder reads or refuses.
fn plain_number(text: &str) -> Option<bool> {
    let bytes = text.as_bytes();
    let digits = |mut at: usize| {
        while bytes.get(at).is_some_and(u8::is_ascii_digit) {
            at += 1;
        }
        at
    };
    let mut at = usize::from(matches!(bytes.first(), Some(b'+' | b'-')));
    // `0` or a digit 1-9 and any digits: no leading zero.
    at = match bytes.get(at)? {
        b'0' => at + 1,
        b'1'..=b'9' => digits(at + 1),
        _ => return None,
    };
    let mut float = false;
    if bytes.get(at) == Some(&b'.') {
        let end = digits(at + 1);
        if end == at + 1 {
            return None;
        }
        (at, float) = (end, true);
    }
    if matches!(bytes.get(at), Some(b'e' | b'E')) {
        let start = at + 1 + usize::from(matches!(bytes.get(at + 1), Some(b'+' | b'-')));
        let end = digits(start);
        if end == start {
            return None;
        }
        (at, float) = (end, true);
    }
    (at == bytes.len()).then_some(float)
}

/// The deserialiser's error: the reason does not matter (the toml crate's pass reports it),
/// so nothing is formatted.
#[derive(Debug)]
pub(crate) struct Refused;

impl fmt::Display for Refused {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str("refused")
    }
}

impl std::error::Error for Refused {}

impl de::Error for Refused {
    fn custom<T: fmt::Display>(_message: T) -> Self {
        Refused
    }
}

/// One node of the tree, as a serde deserialiser (the toml crate's `ValueDeserializer`).
struct Value<'t, 'de> {
    nodes: &'t mut Vec<Node<'de>>,
    id: Id,
}

impl<'de> Deserializer<'de> for Value<'_, 'de> {
    type Error = Refused;

    fn deserialize_any<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Refused> {
        match std::mem::replace(&mut self.nodes[self.id], Node::Taken) {
            Node::String(Cow::Borrowed(text)) => visitor.visit_borrowed_str(text),
            Node::String(Cow::Owned(text)) => visitor.visit_string(text),
            Node::Integer(digits, radix) => {
                if let Ok(value) = i64::from_str_radix(&digits, radix) {
                    visitor.visit_i64(value)
                } else if let Ok(value) = u64::from_str_radix(&digits, radix) {
                    visitor.visit_u64(value)
                } else if let Ok(value) = i128::from_str_radix(&digits, radix) {
                    visitor.visit_i128(value)
                } else if let Ok(value) = u128::from_str_radix(&digits, radix) {
                    visitor.visit_u128(value)
                } else {
                    Err(Refused)
                }
            }
            Node::Float(text) => match text.parse::<f64>() {
                // An overflow to infinity is refused unless infinity is what was written.
                Ok(value) if !value.is_infinite() || text.contains("inf") => visitor.visit_f64(value),
                _ => Err(Refused),
            },
            Node::Boolean(value) => visitor.visit_bool(value),
            Node::Array(array) => visitor.visit_seq(Items {
                nodes: self.nodes,
                items: array.items.into_iter(),
            }),
            Node::Table(table) => visitor.visit_map(Entries {
                nodes: self.nodes,
                entries: table.entries.into_iter(),
                value: None,
            }),
            Node::Taken => Err(Refused),
        }
    }

    // `None` is a missing key: a present one is always `Some`.
    fn deserialize_option<V: Visitor<'de>>(self, visitor: V) -> Result<V::Value, Refused> {
        visitor.visit_some(self)
    }

    fn deserialize_newtype_struct<V: Visitor<'de>>(self, _name: &'static str, visitor: V) -> Result<V::Value, Refused> {
        visitor.visit_newtype_struct(self)
    }

    fn deserialize_enum<V: Visitor<'de>>(
        self,
        _name: &'static str,
        _variants: &'static [&'static str],
        visitor: V,
    ) -> Result<V::Value, Refused> {
        // Only a unit variant written as a string (no scene key is an enum).
        match std::mem::replace(&mut self.nodes[self.id], Node::Taken) {
            Node::String(text) => visitor.visit_enum(IntoDeserializer::<Refused>::into_deserializer(text)),
            _ => Err(Refused),
        }
    }

    serde::forward_to_deserialize_any! {
        bool u8 u16 u32 u64 u128 i8 i16 i32 i64 i128 f32 f64 char str string seq
        bytes byte_buf map unit struct ignored_any unit_struct tuple_struct tuple identifier
    }
}

struct Items<'t, 'de> {
    nodes: &'t mut Vec<Node<'de>>,
    items: std::vec::IntoIter<Id>,
}

impl<'de> SeqAccess<'de> for Items<'_, 'de> {
    type Error = Refused;

    fn next_element_seed<T: DeserializeSeed<'de>>(&mut self, seed: T) -> Result<Option<T::Value>, Refused> {
        match self.items.next() {
            Some(id) => seed.deserialize(Value { nodes: self.nodes, id }).map(Some),
            None => Ok(None),
        }
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.items.len())
    }
}

struct Entries<'t, 'de> {
    nodes: &'t mut Vec<Node<'de>>,
    entries: std::vec::IntoIter<(Cow<'de, str>, Id)>,
    value: Option<Id>,
}

impl<'de> MapAccess<'de> for Entries<'_, 'de> {
    type Error = Refused;

    fn next_key_seed<K: DeserializeSeed<'de>>(&mut self, seed: K) -> Result<Option<K::Value>, Refused> {
        match self.entries.next() {
            Some((key, id)) => {
                self.value = Some(id);
                let key: CowStrDeserializer<'de, Refused> = key.into_deserializer();
                seed.deserialize(key).map(Some)
            }
            None => Ok(None),
        }
    }

    fn next_value_seed<V: DeserializeSeed<'de>>(&mut self, seed: V) -> Result<V::Value, Refused> {
        let id = self.value.take().ok_or(Refused)?;
        seed.deserialize(Value { nodes: self.nodes, id })
    }

    fn size_hint(&self) -> Option<usize> {
        Some(self.entries.len())
    }
}

#[cfg(test)]
#[path = "toml_tree_tests.rs"]
mod tests;

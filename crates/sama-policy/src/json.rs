//! The part of JSON a safetensors header uses, parsed in place (no allocation): one object whose
//! entries are `"__metadata__": {string: string}` and `"name": {"dtype": string, "shape": [int],
//! "data_offsets": [int, int]}`.

/// Largest tensor rank read.
pub const MAX_RANK: usize = 4;

/// One tensor of the header.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Entry<'a> {
    /// Its name.
    pub name: &'a str,
    /// Its dtype (`F32`, …).
    pub dtype: &'a str,
    /// Its shape (first `rank` entries).
    pub shape: [usize; MAX_RANK],
    /// Its rank.
    pub rank: usize,
    /// Start and end of its bytes in the data section.
    pub offsets: (usize, usize),
}

/// One item of the header.
pub enum Item<'a> {
    /// A metadata entry.
    Meta(&'a str, &'a str),
    /// A tensor.
    Tensor(Entry<'a>),
}

struct Cursor<'a> {
    s: &'a str,
    at: usize,
}

type R<T> = Result<T, &'static str>;

impl<'a> Cursor<'a> {
    fn ws(&mut self) {
        while self.at < self.s.len() && self.s.as_bytes()[self.at].is_ascii_whitespace() {
            self.at += 1;
        }
    }

    fn eat(&mut self, c: u8) -> R<()> {
        self.ws();
        if self.s.as_bytes().get(self.at) == Some(&c) {
            self.at += 1;
            Ok(())
        } else {
            Err("malformed JSON header")
        }
    }

    fn peek(&mut self) -> Option<u8> {
        self.ws();
        self.s.as_bytes().get(self.at).copied()
    }

    fn string(&mut self) -> R<&'a str> {
        self.eat(b'"')?;
        let start = self.at;
        let bytes = self.s.as_bytes();
        while self.at < bytes.len() && bytes[self.at] != b'"' {
            if bytes[self.at] == b'\\' {
                return Err("escaped characters in the header are not supported");
            }
            self.at += 1;
        }
        if self.at >= bytes.len() {
            return Err("unterminated string in the header");
        }
        let s = &self.s[start..self.at];
        self.at += 1;
        Ok(s)
    }

    fn integer(&mut self) -> R<usize> {
        self.ws();
        let bytes = self.s.as_bytes();
        let start = self.at;
        let mut v: usize = 0;
        while self.at < bytes.len() && bytes[self.at].is_ascii_digit() {
            v = v
                .checked_mul(10)
                .and_then(|v| v.checked_add((bytes[self.at] - b'0') as usize))
                .ok_or("integer overflow in the header")?;
            self.at += 1;
        }
        if self.at == start {
            return Err("expected a non-negative integer in the header");
        }
        Ok(v)
    }

    /// `[int, …]` into `out`; returns how many.
    fn integers(&mut self, out: &mut [usize]) -> R<usize> {
        self.eat(b'[')?;
        let mut n = 0;
        if self.peek() == Some(b']') {
            self.at += 1;
            return Ok(0);
        }
        loop {
            let v = self.integer()?;
            *out.get_mut(n).ok_or("too many entries in a header array")? = v;
            n += 1;
            match self.peek() {
                Some(b',') => self.at += 1,
                Some(b']') => {
                    self.at += 1;
                    return Ok(n);
                }
                _ => return Err("malformed array in the header"),
            }
        }
    }

    /// Calls `f(key)` for each key of an object; `f` must consume the value.
    fn object(&mut self, f: &mut dyn FnMut(&mut Self, &'a str) -> R<()>) -> R<()> {
        self.eat(b'{')?;
        if self.peek() == Some(b'}') {
            self.at += 1;
            return Ok(());
        }
        loop {
            let key = self.string()?;
            self.eat(b':')?;
            f(self, key)?;
            match self.peek() {
                Some(b',') => self.at += 1,
                Some(b'}') => {
                    self.at += 1;
                    return Ok(());
                }
                _ => return Err("malformed object in the header"),
            }
        }
    }
}

/// Visits every item of the header `s`.
pub fn visit<'a>(s: &'a str, f: &mut dyn FnMut(Item<'a>) -> R<()>) -> R<()> {
    let mut c = Cursor { s, at: 0 };
    c.object(&mut |c, key| {
        if key == "__metadata__" {
            c.object(&mut |c, k| {
                let v = c.string()?;
                f(Item::Meta(k, v))
            })
        } else {
            let mut e = Entry {
                name: key,
                dtype: "",
                shape: [0; MAX_RANK],
                rank: 0,
                offsets: (0, 0),
            };
            let mut offsets = [0usize; 2];
            let mut n_offsets = 0;
            c.object(&mut |c, k| {
                match k {
                    "dtype" => e.dtype = c.string()?,
                    "shape" => e.rank = c.integers(&mut e.shape)?,
                    "data_offsets" => n_offsets = c.integers(&mut offsets)?,
                    _ => return Err("unknown field of a tensor in the header"),
                }
                Ok(())
            })?;
            if n_offsets != 2 || offsets[1] < offsets[0] {
                return Err("a tensor's data_offsets must be [start, end]");
            }
            e.offsets = (offsets[0], offsets[1]);
            f(Item::Tensor(e))
        }
    })
}

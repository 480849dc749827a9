//! lcm-gen's type fingerprints, bit for bit.
//!
//! Base hash (lcmgen.c `lcm_struct_hash`): start at 0x12345678; for every member hash its name,
//! its type name if primitive (nested type names are deliberately not hashed), its number of
//! dimensions (always, also 0), and per dimension the mode and the size text. The update step is
//! `v = ((v << 8) ^ (v >> 55)) + c` on a signed 64-bit value (arithmetic shift) with `c` a C
//! `char`; strings are hashed as their length followed by their bytes.
//!
//! Fingerprint (the generated `_get_hash_recursive`): base hash plus, for every member of struct
//! type (each occurrence), that type's recursive hash with this type added to the parents list
//! (0 for a type already in the list), all mod 2^64, then rotated left by one.

use std::collections::HashMap;

use crate::ast::{Struct, TypeRef};

fn update(v: i64, c: i8) -> i64 {
    (v.wrapping_shl(8) ^ (v >> 55)).wrapping_add(i64::from(c))
}

fn update_str(mut v: i64, s: &str) -> i64 {
    // strlen(s) passed as a char, as lcm-gen does.
    v = update(v, s.len() as u8 as i8);
    for b in s.bytes() {
        v = update(v, b as i8);
    }
    v
}

/// lcm-gen's base hash of one struct.
pub fn base_hash(s: &Struct) -> i64 {
    let mut v: i64 = 0x1234_5678;
    for m in &s.members {
        v = update_str(v, &m.name);
        if let TypeRef::Primitive(p) = m.ty {
            v = update_str(v, p.lcm_name());
        }
        v = update(v, m.dims.len() as u8 as i8);
        for d in &m.dims {
            v = update(v, d.mode() as i8);
            v = update_str(v, d.size_text());
        }
    }
    v
}

/// The fingerprint of `name`; every struct it refers to must be in `types` (by full name).
pub fn fingerprint(name: &str, types: &HashMap<String, Struct>) -> u64 {
    recursive(name, types, &mut Vec::new())
}

fn recursive<'a>(
    name: &'a str,
    types: &'a HashMap<String, Struct>,
    parents: &mut Vec<&'a str>,
) -> u64 {
    if parents.contains(&name) {
        return 0;
    }
    let Some(s) = types.get(name) else {
        return 0;
    };
    parents.push(name);
    let mut h = base_hash(s) as u64;
    for m in &s.members {
        if let TypeRef::Struct(child) = &m.ty {
            h = h.wrapping_add(recursive(child, types, parents));
        }
    }
    parents.pop();
    h.rotate_left(1)
}

//! Every embedded `.spv` agrees with its Rust declaration: same bindings (descriptor type and
//! read/write access, in order) and the same push-constant size. Reads the SPIR-V directly.

use scatternerf::gpu::{Access, BindingKind, KernelDecl};
use std::collections::HashMap;

const OP_DECORATE: u32 = 71;
const OP_MEMBER_DECORATE: u32 = 72;
const OP_VARIABLE: u32 = 59;
const OP_TYPE_POINTER: u32 = 32;
const OP_TYPE_STRUCT: u32 = 30;
const OP_TYPE_INT: u32 = 21;
const OP_TYPE_FLOAT: u32 = 22;
const OP_TYPE_VECTOR: u32 = 23;
const DEC_BINDING: u32 = 33;
const DEC_SET: u32 = 34;
const DEC_NON_WRITABLE: u32 = 24;
const DEC_NON_READABLE: u32 = 25;
const DEC_OFFSET: u32 = 35;
const SC_UNIFORM: u32 = 2;
const SC_PUSH: u32 = 9;
const SC_STORAGE: u32 = 12;

#[derive(Default)]
struct Module {
    bindings: HashMap<u32, u32>,
    sets: HashMap<u32, u32>,
    member_flags: HashMap<u32, (bool, bool, usize)>, // struct -> (any writable, any readable, members seen)
    var_flags: HashMap<u32, (bool, bool)>,
    offsets: HashMap<(u32, u32), u32>,
    pointers: HashMap<u32, (u32, u32)>,
    variables: Vec<(u32, u32, u32)>, // id, pointer type, storage class
    structs: HashMap<u32, Vec<u32>>,
    scalar_bytes: HashMap<u32, u32>,
}

fn parse(bytes: &[u8]) -> Module {
    let w: Vec<u32> = bytes.chunks_exact(4).map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
    assert_eq!(w[0], 0x0723_0203);
    let mut m = Module::default();
    let mut i = 5;
    while i < w.len() {
        let (count, op) = ((w[i] >> 16) as usize, w[i] & 0xffff);
        let a = &w[i + 1..i + count];
        match op {
            OP_DECORATE => match a[1] {
                DEC_BINDING => {
                    m.bindings.insert(a[0], a[2]);
                }
                DEC_SET => {
                    m.sets.insert(a[0], a[2]);
                }
                DEC_NON_WRITABLE => m.var_flags.entry(a[0]).or_insert((true, true)).0 = false,
                DEC_NON_READABLE => m.var_flags.entry(a[0]).or_insert((true, true)).1 = false,
                _ => {}
            },
            OP_MEMBER_DECORATE => match a[2] {
                DEC_NON_WRITABLE => {
                    m.member_flags.entry(a[0]).or_insert((false, false, 0)).2 += 1;
                }
                DEC_NON_READABLE => {
                    m.member_flags.entry(a[0]).or_insert((false, false, 0)).1 = true;
                }
                DEC_OFFSET => {
                    m.offsets.insert((a[0], a[1]), a[3]);
                }
                _ => {}
            },
            OP_TYPE_POINTER => {
                m.pointers.insert(a[0], (a[1], a[2]));
            }
            OP_VARIABLE => m.variables.push((a[1], a[0], a[2])),
            OP_TYPE_STRUCT => {
                m.structs.insert(a[0], a[1..].to_vec());
            }
            OP_TYPE_INT | OP_TYPE_FLOAT => {
                m.scalar_bytes.insert(a[0], a[1] / 8);
            }
            OP_TYPE_VECTOR => {
                let b = m.scalar_bytes.get(&a[1]).copied().unwrap_or(0) * a[2];
                m.scalar_bytes.insert(a[0], b);
            }
            _ => {}
        }
        i += count.max(1);
    }
    m
}

fn check(decl: &KernelDecl) {
    let m = parse(decl.spirv);
    let mut found: Vec<(u32, BindingKind, Access)> = Vec::new();
    let mut push_size = 0;
    for &(id, ptr, sc) in &m.variables {
        let pointee = m.pointers.get(&ptr).map(|p| p.1).unwrap_or(0);
        match sc {
            SC_PUSH => {
                let members = &m.structs[&pointee];
                let last = members.len() as u32 - 1;
                push_size = m.offsets[&(pointee, last)] + m.scalar_bytes[&members[last as usize]];
            }
            SC_UNIFORM | SC_STORAGE => {
                assert_eq!(m.sets.get(&id), Some(&0), "{}: binding outside set 0", decl.name);
                let binding = m.bindings[&id];
                let kind = if sc == SC_UNIFORM { BindingKind::Uniform } else { BindingKind::Storage };
                let members = m.structs.get(&pointee).map(|s| s.len()).unwrap_or(0);
                let (var_w, var_r) = m.var_flags.get(&id).copied().unwrap_or((true, true));
                let (_, member_nonreadable, nonwritable_members) =
                    m.member_flags.get(&pointee).copied().unwrap_or_default();
                let writes = var_w && !(members > 0 && nonwritable_members == members) && kind == BindingKind::Storage;
                let reads = var_r && !member_nonreadable;
                let access = match (reads, writes) {
                    (true, true) => Access::ReadWrite,
                    (false, true) => Access::Write,
                    _ => Access::Read,
                };
                found.push((binding, kind, access));
            }
            _ => {}
        }
    }
    found.sort_by_key(|f| f.0);
    let declared: Vec<(u32, BindingKind, Access)> =
        decl.bindings.iter().enumerate().map(|(i, b)| (i as u32, b.kind, b.access)).collect();
    assert_eq!(found, declared, "{}: SPIR-V bindings (left) differ from the Rust declaration (right)", decl.name);
    assert_eq!(push_size, decl.push_size, "{}: push-constant block size", decl.name);
}

#[test]
fn every_kernel_matches_its_declaration() {
    for decl in scatternerf::kernels::all() {
        check(decl);
    }
}

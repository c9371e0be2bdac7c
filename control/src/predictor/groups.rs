//! Motor groups (paper Table S3): which dofs share one pooled model of G_h
//! and which dofs each of its queries reads.

use retarget::{FingerName, Hand, HandFamily};

/// Motor groups of a hand (paper Table S3): group name and its queries
/// (each the dofs whose features a query reads and whose torques it returns).
/// Wuji family: `j1j2` pairs (MCP flexion + abduction) and pooled `j3j4`
/// singles (PIP, DIP), thumb included; a finger without an abduction dof
/// (wuji15) puts its j1 into the pooled singles. Inspire: `non_thumb`
/// singles and a `thumb` pair.
pub fn motor_groups(hand: &Hand) -> Vec<(&'static str, Vec<Vec<usize>>)> {
    if hand.family == HandFamily::Inspire {
        let mut singles = Vec::new();
        let mut thumb = Vec::new();
        for f in &hand.fingers {
            if f.name == FingerName::Thumb && f.dofs.len() == 2 {
                thumb.push(f.dofs.clone());
            } else {
                singles.extend(f.dofs.iter().map(|&d| vec![d]));
            }
        }
        vec![("non_thumb", singles), ("thumb", thumb)]
    } else {
        let mut pairs = Vec::new();
        let mut singles = Vec::new();
        for f in &hand.fingers {
            if f.dofs.len() >= 4 {
                pairs.push(vec![f.dofs[0], f.dofs[1]]);
                singles.extend(f.dofs[2..].iter().map(|&d| vec![d]));
            } else {
                singles.extend(f.dofs.iter().map(|&d| vec![d]));
            }
        }
        vec![("j1j2", pairs), ("j3j4", singles)]
    }
}

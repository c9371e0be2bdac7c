//! Compiles `proto/dexstudio/v1/dexstudio.proto` (pure Rust: protox, no
//! protoc) into the Rust types (prost) and the FileDescriptorSet that every
//! MCAP schema record of ours embeds.

use std::path::PathBuf;

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let proto = "proto/dexstudio/v1/dexstudio.proto";
    println!("cargo:rerun-if-changed={proto}");
    let mut compiler = protox::Compiler::new(["proto"])?;
    compiler.include_source_info(true).include_imports(true);
    compiler.open_file("dexstudio/v1/dexstudio.proto")?;
    let fds = compiler.file_descriptor_set();
    let out = PathBuf::from(std::env::var("OUT_DIR")?);
    std::fs::write(
        out.join("dexstudio_v1_descriptor.bin"),
        prost::Message::encode_to_vec(&fds),
    )?;
    prost_build::Config::new().compile_fds(fds)?;
    Ok(())
}
